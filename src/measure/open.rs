//! The file-system edge of the readers: opens a record by path. A `.npy` file; a Photron
//! `.cih`/`.cihx` header (its `.mraw` beside it) or a directory holding exactly one header; a
//! directory of `.png`/`.pgm` frames in name order, numbers in names read as numbers.

use std::fs::File;
use std::path::{Path, PathBuf};

use super::frames::{FrameError, FrameInfo, FrameSource};
use super::images::{decode_pgm, decode_png, Image};
use super::npy::NpyReader;
use super::photron::{mraw_path, parse_header, MrawReader};

fn shown(path: &Path) -> String {
    path.display().to_string()
}

fn ext_lower(path: &Path) -> String {
    path.extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase()
}

/// Unbuffered: the readers read whole frames (or a tracker's band of rows, seeking past the
/// rest) in one call each, where a buffer would only add a copy and read the skipped rows.
fn open_file(path: &Path) -> Result<File, FrameError> {
    File::open(path).map_err(|e| FrameError::new(&shown(path), format!("cannot open: {e}")))
}

/// Opens any supported record.
pub fn open_frames(path: &Path) -> Result<Box<dyn FrameSource + Send>, FrameError> {
    if path.is_dir() {
        return open_dir(path);
    }
    // Said before the extension is read, which a missing folder's name lacks (other errors,
    // such as permission, come from opening the file itself).
    if let Err(e) = std::fs::metadata(path) {
        if e.kind() == std::io::ErrorKind::NotFound {
            return Err(FrameError::new(&shown(path), "no such file or directory"));
        }
    }
    match ext_lower(path).as_str() {
        "npy" => Ok(Box::new(NpyReader::new(open_file(path)?, &shown(path))?)),
        "cih" | "cihx" => open_photron(path),
        "mraw" => {
            let header = ["cihx", "cih"]
                .iter()
                .map(|e| path.with_extension(e))
                .find(|p| p.exists())
                .ok_or_else(|| {
                    FrameError::new(&shown(path), "no .cih or .cihx header beside this .mraw")
                })?;
            open_photron(&header)
        }
        "" => Err(FrameError::new(
            &shown(path),
            "has no extension to tell its frame format: give a .npy, a Photron .cih/.cihx, or a directory of .png/.pgm frames",
        )),
        e => Err(FrameError::new(
            &shown(path),
            format!("unknown frame format '.{e}': give a .npy, a Photron .cih/.cihx, or a directory of .png/.pgm frames"),
        )),
    }
}

fn open_photron(header: &Path) -> Result<Box<dyn FrameSource + Send>, FrameError> {
    let bytes = std::fs::read(header)
        .map_err(|e| FrameError::new(&shown(header), format!("cannot read: {e}")))?;
    let h = parse_header(&bytes, &shown(header))?;
    let mraw = mraw_path(header);
    if !mraw.exists() {
        return Err(FrameError::new(
            &shown(header),
            format!("its pixel data {} is missing", shown(&mraw)),
        ));
    }
    Ok(Box::new(MrawReader::new(
        open_file(&mraw)?,
        h,
        &shown(&mraw),
    )?))
}

fn open_dir(dir: &Path) -> Result<Box<dyn FrameSource + Send>, FrameError> {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| FrameError::new(&shown(dir), format!("cannot list: {e}")))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    entries.sort();
    let headers: Vec<&PathBuf> = entries
        .iter()
        .filter(|p| matches!(ext_lower(p).as_str(), "cih" | "cihx"))
        .collect();
    if headers.len() == 1 {
        return open_photron(headers[0]);
    }
    if headers.len() > 1 {
        let names: Vec<String> = headers.iter().map(|p| shown(p)).collect();
        return Err(FrameError::new(
            &shown(dir),
            format!(
                "holds {} Photron headers ({}): give the one recording's .cih or .cihx file",
                headers.len(),
                names.join(", ")
            ),
        ));
    }
    let mut images: Vec<PathBuf> = entries
        .iter()
        .filter(|p| matches!(ext_lower(p).as_str(), "png" | "pgm"))
        .cloned()
        .collect();
    // In name order with numbers read as numbers: frame_2 before frame_10, as a camera that
    // does not pad its counters means them.
    images.sort_by(|a, b| natural_order(&a.to_string_lossy(), &b.to_string_lossy()));
    if images.is_empty() {
        return Err(FrameError::new(
            &shown(dir),
            "holds no frames: expected one Photron header or .png/.pgm files",
        ));
    }
    ImageFolder::new(images).map(|f| Box::new(f) as Box<dyn FrameSource + Send>)
}

/// Compares names character by character, a run of digits against a run of digits as
/// numbers ("f2" < "f10"); names equal so ("f02", "f2") fall back to the text.
pub fn natural_order(a: &str, b: &str) -> std::cmp::Ordering {
    use std::cmp::Ordering;
    let digits_end = |s: &str| s.find(|c: char| !c.is_ascii_digit()).unwrap_or(s.len());
    let (mut x, mut y) = (a, b);
    loop {
        match (x.chars().next(), y.chars().next()) {
            (None, None) => return a.cmp(b),
            (None, Some(_)) => return Ordering::Less,
            (Some(_), None) => return Ordering::Greater,
            (Some(c), Some(d)) if c.is_ascii_digit() && d.is_ascii_digit() => {
                let (xe, ye) = (digits_end(x), digits_end(y));
                let (nx, ny) = (
                    x[..xe].trim_start_matches('0'),
                    y[..ye].trim_start_matches('0'),
                );
                let order = nx.len().cmp(&ny.len()).then_with(|| nx.cmp(ny));
                if order.is_ne() {
                    return order;
                }
                (x, y) = (&x[xe..], &y[ye..]);
            }
            (Some(c), Some(d)) => {
                if c != d {
                    return c.cmp(&d);
                }
                (x, y) = (&x[c.len_utf8()..], &y[d.len_utf8()..]);
            }
        }
    }
}

/// A directory of single-image frames; the first frame fixes the size and bit depth.
pub struct ImageFolder {
    files: Vec<PathBuf>,
    info: FrameInfo,
    next: usize,
}

fn decode(path: &Path) -> Result<Image, FrameError> {
    let bytes = std::fs::read(path)
        .map_err(|e| FrameError::new(&shown(path), format!("cannot read: {e}")))?;
    if ext_lower(path) == "png" {
        decode_png(&bytes, &shown(path))
    } else {
        decode_pgm(&bytes, &shown(path))
    }
}

impl ImageFolder {
    pub fn new(files: Vec<PathBuf>) -> Result<Self, FrameError> {
        let first = decode(&files[0])?;
        Ok(Self {
            info: FrameInfo {
                width_px: first.width_px,
                height_px: first.height_px,
                frames: files.len(),
                bit_depth: first.bit_depth,
                record_rate_hz: None,
            },
            files,
            next: 0,
        })
    }
}

impl FrameSource for ImageFolder {
    fn info(&self) -> FrameInfo {
        self.info
    }

    fn next_frame(&mut self, out: &mut Vec<u16>) -> Result<bool, FrameError> {
        let Some(path) = self.files.get(self.next) else {
            return Ok(false);
        };
        let img = decode(path)?;
        if (img.width_px, img.height_px) != (self.info.width_px, self.info.height_px) {
            return Err(FrameError::new(
                &shown(path),
                format!(
                    "frame {} is {} x {} px where the first frame is {} x {} px: frames must share one size",
                    self.next, img.width_px, img.height_px, self.info.width_px, self.info.height_px
                ),
            ));
        }
        out.clear();
        out.extend_from_slice(&img.pixels);
        self.next += 1;
        Ok(true)
    }
}

#[cfg(test)]
mod tests {
    use super::natural_order;

    #[test]
    fn numbers_in_names_order_as_numbers() {
        let mut names = vec![
            "f10.png", "f2.png", "f1.png", "f02.png", "g1.png", "f.png", "f1a.png", "",
        ];
        names.sort_by(|a, b| natural_order(a, b));
        // Equal numbers written differently fall back to the text ("f02" < "f2").
        assert_eq!(
            names,
            ["", "f.png", "f1.png", "f1a.png", "f02.png", "f2.png", "f10.png", "g1.png"]
        );
        assert!(natural_order("frame_999", "frame_1000").is_lt());
        assert!(natural_order("é2", "é10").is_lt());
    }
}
