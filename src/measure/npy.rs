//! NumPy `.npy` records: uint8 or uint16 (either byte order), C order, shape (T, H, W).
//! Format: <https://numpy.org/doc/stable/reference/generated/numpy.lib.format.html>.

use std::io::{Read, Seek};

use super::frames::{
    check_data_len, check_geometry, read_frame_bytes, stream_len, FrameError, FrameInfo,
    FrameSource,
};

pub struct NpyReader<R> {
    inner: R,
    file: String,
    info: FrameInfo,
    bytes_per_pixel: usize,
    big_endian: bool,
    next: usize,
    raw: Vec<u8>,
    /// Bytes between the stream position and the start of frame `next` (a band read stops
    /// inside a frame).
    behind: u64,
}

/// The value of `'key': value` in the header dict, up to the next top-level comma or brace.
fn dict_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let start = header
        .find(&format!("'{key}'"))
        .or_else(|| header.find(&format!("\"{key}\"")))?;
    let rest = header[start + key.len() + 2..].trim_start();
    let rest = rest.strip_prefix(':')?.trim_start();
    let end = if rest.starts_with('(') {
        rest.find(')')? + 1
    } else {
        rest.find([',', '}']).unwrap_or(rest.len())
    };
    Some(rest[..end].trim())
}

impl<R: Read + Seek> NpyReader<R> {
    /// Parses the header; `file` names the stream in errors.
    pub fn new(mut inner: R, file: &str) -> Result<Self, FrameError> {
        let err = |m: String| FrameError::new(file, m);
        let total = stream_len(&mut inner, file)?;
        let mut magic = [0u8; 8];
        inner
            .read_exact(&mut magic)
            .map_err(|_| err("not a .npy file: shorter than its 8-byte preamble".into()))?;
        if &magic[..6] != b"\x93NUMPY" {
            return Err(err(
                "not a .npy file: the magic string \\x93NUMPY is missing".into(),
            ));
        }
        let (len_bytes, utf8) = match magic[6] {
            1 => (2, false),
            2 => (4, false),
            3 => (4, true),
            v => return Err(err(format!("unsupported .npy format version {v}"))),
        };
        let mut len = [0u8; 4];
        inner
            .read_exact(&mut len[..len_bytes])
            .map_err(|_| err("truncated .npy header".into()))?;
        let header_len = u32::from_le_bytes(len) as usize;
        let preamble = 8 + len_bytes as u64;
        if preamble + header_len as u64 > total {
            return Err(err(format!(
                "truncated: the header claims {header_len} bytes but the file has {total}"
            )));
        }
        let mut header = vec![0u8; header_len];
        inner
            .read_exact(&mut header)
            .map_err(|e| err(format!("cannot read the header: {e}")))?;
        let header = if utf8 {
            String::from_utf8(header).map_err(|_| err("the header is not UTF-8".into()))?
        } else {
            header.iter().map(|&b| b as char).collect()
        };
        let descr = dict_value(&header, "descr")
            .ok_or_else(|| err("the header has no 'descr'".into()))?
            .trim_matches(['\'', '"']);
        let (bytes_per_pixel, big_endian, bit_depth) = match descr {
            "|u1" | "u1" | "<u1" | ">u1" => (1, false, 8),
            "<u2" | "=u2" => (2, false, 16),
            ">u2" => (2, true, 16),
            d => {
                return Err(err(format!(
                    "unsupported dtype '{d}': frames must be uint8 or uint16"
                )))
            }
        };
        match dict_value(&header, "fortran_order") {
            Some("False") => {}
            Some("True") => {
                return Err(err(
                    "Fortran-ordered arrays are not supported; save with C order".into(),
                ))
            }
            _ => return Err(err("the header has no valid 'fortran_order'".into())),
        }
        let shape =
            dict_value(&header, "shape").ok_or_else(|| err("the header has no 'shape'".into()))?;
        let dims: Vec<usize> = shape
            .trim_matches(['(', ')'])
            .split(',')
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .map(|s| s.parse::<usize>())
            .collect::<Result<_, _>>()
            .map_err(|_| err(format!("shape {shape} is not a tuple of sizes")))?;
        let [frames, height_px, width_px] = dims[..] else {
            return Err(err(format!(
                "shape {shape} has {} dimensions; frames must be (T, H, W)",
                dims.len()
            )));
        };
        check_geometry(file, width_px, height_px, frames)?;
        let frame_bytes = (width_px * height_px * bytes_per_pixel) as u64;
        check_data_len(
            file,
            total - preamble - header_len as u64,
            frame_bytes,
            frames,
        )?;
        Ok(Self {
            inner,
            file: file.to_string(),
            info: FrameInfo {
                width_px,
                height_px,
                frames,
                bit_depth,
                record_rate_hz: None,
            },
            bytes_per_pixel,
            big_endian,
            next: 0,
            raw: vec![0; frame_bytes as usize],
            behind: 0,
        })
    }
}

impl<R: Read + Seek> FrameSource for NpyReader<R> {
    fn info(&self) -> FrameInfo {
        self.info
    }

    fn next_frame(&mut self, out: &mut Vec<u16>) -> Result<bool, FrameError> {
        self.next_frame_rows(out, 0..self.info.height_px)
    }

    /// Seeks past the rows outside `rows` (no reading, no decoding).
    fn next_frame_rows(
        &mut self,
        out: &mut Vec<u16>,
        rows: std::ops::Range<usize>,
    ) -> Result<bool, FrameError> {
        if self.next >= self.info.frames {
            return Ok(false);
        }
        let (w, h) = (self.info.width_px, self.info.height_px);
        let rows = rows.start.min(h)..rows.end.min(h);
        let row_bytes = (w * self.bytes_per_pixel) as u64;
        let skip = self.behind + rows.start as u64 * row_bytes;
        if skip > 0 {
            self.inner.seek_relative(skip as i64).map_err(|e| {
                FrameError::new(
                    &self.file,
                    format!("cannot seek to frame {}: {e}", self.next),
                )
            })?;
        }
        let band = &mut self.raw[..rows.len() * row_bytes as usize];
        read_frame_bytes(&mut self.inner, band, &self.file, self.next)?;
        self.behind = (h - rows.end) as u64 * row_bytes;
        out.resize(w * h, 0);
        let out = &mut out[rows.start * w..rows.end * w];
        match (self.bytes_per_pixel, self.big_endian) {
            (1, _) => out
                .iter_mut()
                .zip(band.iter())
                .for_each(|(o, &b)| *o = b as u16),
            (_, false) => out
                .iter_mut()
                .zip(band.chunks_exact(2))
                .for_each(|(o, c)| *o = u16::from_le_bytes([c[0], c[1]])),
            (_, true) => out
                .iter_mut()
                .zip(band.chunks_exact(2))
                .for_each(|(o, c)| *o = u16::from_be_bytes([c[0], c[1]])),
        }
        self.next += 1;
        Ok(true)
    }
}

/// Encodes frames as a version-1 `.npy` (uint8 when `bit_depth <= 8`, else little-endian
/// uint16): for tests, benches and exported renders.
pub fn write_npy(
    width_px: usize,
    height_px: usize,
    bit_depth: u32,
    frames: &[Vec<u16>],
) -> Vec<u8> {
    let descr = if bit_depth <= 8 { "|u1" } else { "<u2" };
    let mut header = format!(
        "{{'descr': '{descr}', 'fortran_order': False, 'shape': ({}, {height_px}, {width_px}), }}",
        frames.len()
    );
    // Pad so the data starts at a multiple of 64 bytes, ending with a newline.
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for f in frames {
        if bit_depth <= 8 {
            out.extend(f.iter().map(|&p| p.min(255) as u8));
        } else {
            out.extend(f.iter().flat_map(|p| p.to_le_bytes()));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use std::io::Cursor;

    use super::*;

    fn frames(n: usize, w: usize, h: usize, scale: u16) -> Vec<Vec<u16>> {
        (0..n)
            .map(|k| (0..w * h).map(|i| ((i + k) as u16 % 251) * scale).collect())
            .collect()
    }

    #[test]
    fn round_trips_uint8_and_uint16() {
        for (depth, scale) in [(8, 1), (16, 257)] {
            let fs = frames(3, 5, 4, scale);
            let bytes = write_npy(5, 4, depth, &fs);
            let mut r = NpyReader::new(Cursor::new(bytes), "x.npy").unwrap();
            assert_eq!(
                (r.info().width_px, r.info().height_px, r.info().frames),
                (5, 4, 3)
            );
            let mut buf = Vec::new();
            for f in &fs {
                assert!(r.next_frame(&mut buf).unwrap());
                assert_eq!(&buf, f);
            }
            assert!(!r.next_frame(&mut buf).unwrap());
        }
    }

    #[test]
    fn band_reads_decode_their_rows_and_keep_the_stream_in_step() {
        for (depth, scale) in [(8, 1), (16, 257)] {
            let fs = frames(5, 5, 4, scale);
            let mut r = NpyReader::new(Cursor::new(write_npy(5, 4, depth, &fs)), "x.npy").unwrap();
            let mut buf = Vec::new();
            // Bands, a whole frame after a band, an empty band, and a band past the bottom.
            for (f, rows) in fs.iter().zip([1..3, 0..4, 2..4, 3..3, 3..9]) {
                assert!(r.next_frame_rows(&mut buf, rows.clone()).unwrap());
                assert_eq!(buf.len(), 20);
                let rows = rows.start * 5..rows.end.min(4) * 5;
                assert_eq!(&buf[rows.clone()], &f[rows]);
            }
            assert!(!r.next_frame_rows(&mut buf, 0..1).unwrap());
        }
    }

    #[test]
    fn truncated_file_names_the_file_and_the_mismatch() {
        let mut bytes = write_npy(5, 4, 8, &frames(3, 5, 4, 1));
        bytes.truncate(bytes.len() - 7);
        let e = NpyReader::new(Cursor::new(bytes), "rec.npy").err().unwrap();
        assert_eq!(e.file, "rec.npy");
        assert!(
            e.message.contains("truncated") && e.message.contains("3 frames"),
            "{e}"
        );
    }

    #[test]
    fn refuses_other_dtypes_and_shapes() {
        let good = write_npy(2, 2, 8, &frames(1, 2, 2, 1));
        let replace = |from: &[u8], to: &[u8]| {
            let at = good.windows(from.len()).position(|w| w == from).unwrap();
            let mut b = good.clone();
            b[at..at + to.len()].copy_from_slice(to);
            b
        };
        let float = replace(b"|u1", b"<f4");
        let e = NpyReader::new(Cursor::new(float), "f.npy").err().unwrap();
        assert!(e.message.contains("uint8 or uint16"), "{e}");
        let flat = replace(b"(1, 2, 2)", b"(4,)     ");
        let e = NpyReader::new(Cursor::new(flat), "s.npy").err().unwrap();
        assert!(e.message.contains("(T, H, W)"), "{e}");
    }
}
