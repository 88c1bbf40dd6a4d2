//! Photron FASTCAM records: a header (`.cih`, `Key : value` text lines; or `.cihx`, a short
//! binary preamble then an XML document) and the pixel data (`.mraw`) beside it.
//!
//! `.mraw` frames follow each other without gaps, rows top to bottom:
//! - 8 bit: one byte per pixel;
//! - 12 bit packed: 3 bytes hold 2 pixels, p0 = b0 << 4 | b1 >> 4, p1 = (b1 & 15) << 8 | b2;
//! - 16 bit: little-endian words whose `effective bit depth` bits sit on the `side` given
//!   (Lower: the value as is; Higher: shifted down by 16 - depth).

use std::io::{Read, Seek};
use std::path::{Path, PathBuf};

use super::frames::{
    check_data_len, check_geometry, read_frame_bytes, stream_len, FrameError, FrameInfo,
    FrameSource,
};

/// What the header says about the record.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhotronHeader {
    pub width_px: usize,
    pub height_px: usize,
    pub frames: usize,
    /// Bits per stored pixel: 8, 12 (packed) or 16.
    pub storage_bits: u32,
    /// Bits that carry the signal (at most `storage_bits`).
    pub effective_bits: u32,
    /// True when the effective bits sit at the top of a 16-bit word.
    pub high_side: bool,
    pub record_rate_hz: Option<f64>,
}

impl PhotronHeader {
    pub fn frame_bytes(&self) -> u64 {
        (self.width_px * self.height_px) as u64 * self.storage_bits as u64 / 8
    }
}

/// Parses `.cih` or `.cihx` header bytes (recognised by content, not by name).
pub fn parse_header(bytes: &[u8], file: &str) -> Result<PhotronHeader, FrameError> {
    let err = |m: String| FrameError::new(file, m);
    let xml_at = bytes.windows(5).position(|w| w == b"<cih>");
    let text = String::from_utf8_lossy(bytes);
    let get = |xml_tag: &str, cih_key: &str| -> Option<String> {
        if xml_at.is_some() {
            // The first element of this name: width/height appear first under imageFileInfo,
            // which equals the imageDataInfo one in every file seen.
            let open = format!("<{xml_tag}>");
            let start = text.find(&open)? + open.len();
            let end = text[start..].find('<')? + start;
            Some(text[start..end].trim().to_string())
        } else {
            text.lines().find_map(|line| {
                let (k, v) = line.split_once(':')?;
                (k.trim() == cih_key).then(|| v.trim().to_string())
            })
        }
    };
    if xml_at.is_none()
        && !text.contains("Camera Information Header")
        && get("", "Image Width").is_none()
    {
        return Err(err(
            "not a Photron header: neither a .cihx XML document nor .cih 'Key : value' lines"
                .into(),
        ));
    }
    let number = |xml_tag: &str, cih_key: &str| -> Result<usize, FrameError> {
        let v = get(xml_tag, cih_key).ok_or_else(|| {
            err(format!(
                "the header has no {}",
                if xml_at.is_some() { xml_tag } else { cih_key }
            ))
        })?;
        v.parse::<usize>()
            .map_err(|_| err(format!("{cih_key} = '{v}' is not a whole number")))
    };
    let width_px = number("width", "Image Width")?;
    let height_px = number("height", "Image Height")?;
    let frames = number("totalFrame", "Total Frame")?;
    let storage_bits = number("bit", "Color Bit")? as u32;
    if !matches!(storage_bits, 8 | 12 | 16) {
        return Err(err(format!(
            "unsupported bit depth {storage_bits}: .mraw pixels must be 8, 12 (packed) or 16 bit"
        )));
    }
    let effective_bits = match get("depth", "EffectiveBit Depth") {
        Some(v) => v
            .parse::<u32>()
            .ok()
            .filter(|&b| (1..=storage_bits).contains(&b))
            .ok_or_else(|| {
                err(format!(
                    "effective bit depth '{v}' must lie in 1..={storage_bits}"
                ))
            })?,
        None => storage_bits,
    };
    let high_side =
        get("side", "EffectiveBit Side").is_some_and(|s| s.eq_ignore_ascii_case("higher"));
    if let Some(format) = get("fileFormat", "File Format") {
        if !format.eq_ignore_ascii_case("mraw") {
            return Err(err(format!(
                "file format '{format}': only MRaw records are supported"
            )));
        }
    }
    let record_rate_hz = get("recordRate", "Record Rate(fps)")
        .and_then(|v| v.parse::<f64>().ok())
        .filter(|r| r.is_finite() && *r > 0.0);
    check_geometry(file, width_px, height_px, frames)?;
    if storage_bits == 12 && (width_px * height_px) % 2 != 0 {
        return Err(err(format!(
            "12-bit packed frames need an even pixel count, got {width_px} x {height_px}"
        )));
    }
    Ok(PhotronHeader {
        width_px,
        height_px,
        frames,
        storage_bits,
        effective_bits,
        high_side,
        record_rate_hz,
    })
}

/// The `.mraw` beside a header: same stem, extension `mraw` (or `MRAW`).
pub fn mraw_path(header: &Path) -> PathBuf {
    let lower = header.with_extension("mraw");
    let upper = header.with_extension("MRAW");
    if !lower.exists() && upper.exists() {
        upper
    } else {
        lower
    }
}

/// Decodes `.mraw` pixel data as its header describes it.
pub struct MrawReader<R> {
    inner: R,
    file: String,
    header: PhotronHeader,
    next: usize,
    raw: Vec<u8>,
}

impl<R: Read + Seek> MrawReader<R> {
    pub fn new(mut inner: R, header: PhotronHeader, file: &str) -> Result<Self, FrameError> {
        let len = stream_len(&mut inner, file)?;
        check_data_len(file, len, header.frame_bytes(), header.frames)?;
        Ok(Self {
            inner,
            file: file.to_string(),
            raw: vec![0; header.frame_bytes() as usize],
            header,
            next: 0,
        })
    }
}

impl<R: Read + Seek> FrameSource for MrawReader<R> {
    fn info(&self) -> FrameInfo {
        FrameInfo {
            width_px: self.header.width_px,
            height_px: self.header.height_px,
            frames: self.header.frames,
            bit_depth: self.header.effective_bits,
            record_rate_hz: self.header.record_rate_hz,
        }
    }

    fn next_frame(&mut self, out: &mut Vec<u16>) -> Result<bool, FrameError> {
        if self.next >= self.header.frames {
            return Ok(false);
        }
        read_frame_bytes(&mut self.inner, &mut self.raw, &self.file, self.next)?;
        out.clear();
        let h = &self.header;
        match h.storage_bits {
            8 => out.extend(self.raw.iter().map(|&b| b as u16)),
            12 => out.extend(self.raw.chunks_exact(3).flat_map(|c| {
                let (b0, b1, b2) = (c[0] as u16, c[1] as u16, c[2] as u16);
                [(b0 << 4) | (b1 >> 4), ((b1 & 15) << 8) | b2]
            })),
            _ => {
                let shift = if h.high_side {
                    16 - h.effective_bits
                } else {
                    0
                };
                let mask = ((1u32 << h.effective_bits) - 1) as u16;
                let words = self
                    .raw
                    .chunks_exact(2)
                    .map(|c| u16::from_le_bytes([c[0], c[1]]));
                // Lower-side words must fit the effective depth: bits above it mean the header's
                // depth or side is wrong, and masking them would corrupt the image unseen.
                if !h.high_side {
                    if let Some((i, word)) = words.clone().enumerate().find(|&(_, w)| w > mask) {
                        let w = h.width_px;
                        return Err(FrameError::new(
                            &self.file,
                            format!(
                                "frame {}, pixel (x {}, y {}): value {} exceeds the header's \
                                 {}-bit EffectiveBit Depth on the lower side (at most {mask}); \
                                 the header's EffectiveBit Depth or Side does not match the data",
                                self.next,
                                i % w,
                                i / w,
                                word,
                                h.effective_bits
                            ),
                        ));
                    }
                }
                out.extend(words.map(|word| (word >> shift) & mask))
            }
        }
        self.next += 1;
        Ok(true)
    }
}

#[cfg(test)]
mod tests {
    use std::io::Cursor;

    use super::*;

    const CIH: &str = "#Camera Information Header\r\nRecord Rate(fps) : 1000\r\nTotal Frame : 2\r\nImage Width : 4\r\nImage Height : 2\r\nColor Bit : 12\r\nFile Format : MRaw\r\nEffectiveBit Depth : 12\r\nEffectiveBit Side : Lower\r\n";

    #[test]
    fn parses_a_text_header() {
        let h = parse_header(CIH.as_bytes(), "a.cih").unwrap();
        assert_eq!(
            (h.width_px, h.height_px, h.frames, h.storage_bits),
            (4, 2, 2, 12)
        );
        assert_eq!(h.record_rate_hz, Some(1000.0));
        assert_eq!(h.frame_bytes(), 12);
    }

    #[test]
    fn unpacks_12_bit_pixels() {
        let h = parse_header(CIH.as_bytes(), "a.cih").unwrap();
        // Pixels 0xABC, 0xDEF packed as AB CD EF; then zeros; frame 1 all 0xFFF.
        let mut data = vec![0xAB, 0xCD, 0xEF];
        data.extend([0u8; 9]);
        data.extend([0xFFu8; 12]);
        let mut r = MrawReader::new(Cursor::new(data), h, "a.mraw").unwrap();
        let mut buf = Vec::new();
        assert!(r.next_frame(&mut buf).unwrap());
        assert_eq!(&buf[..3], &[0xABC, 0xDEF, 0]);
        assert!(r.next_frame(&mut buf).unwrap());
        assert!(buf.iter().all(|&p| p == 0xFFF));
        assert!(!r.next_frame(&mut buf).unwrap());
    }

    #[test]
    fn short_mraw_is_reported_as_truncated() {
        let h = parse_header(CIH.as_bytes(), "a.cih").unwrap();
        let e = MrawReader::new(Cursor::new(vec![0u8; 20]), h, "a.mraw")
            .err()
            .unwrap();
        assert_eq!(e.file, "a.mraw");
        assert!(
            e.message.contains("truncated") && e.message.contains("24 bytes"),
            "{e}"
        );
    }

    #[test]
    fn unpacks_16_and_8_bit_words_and_refuses_bits_above_the_effective_depth() {
        let mut buf = Vec::new();
        let sixteen = |side: &str| {
            CIH.replace("Color Bit : 12", "Color Bit : 16")
                .replace("Side : Lower", &format!("Side : {side}"))
        };
        let words = |ws: [u16; 8]| -> Vec<u8> {
            ws.iter().flat_map(|w| w.to_le_bytes()).collect::<Vec<u8>>()
        };
        // Lower side: the word is the value.
        let h = parse_header(sixteen("Lower").as_bytes(), "c.cih").unwrap();
        let mut data = words([0, 1, 4095, 7, 0, 0, 0, 0]);
        data.extend(words([0, 0, 0, 0, 0, 0, 0x1000, 0]));
        let mut r = MrawReader::new(Cursor::new(data), h, "c.mraw").unwrap();
        assert!(r.next_frame(&mut buf).unwrap());
        assert_eq!(&buf[..4], &[0, 1, 4095, 7]);
        let e = r.next_frame(&mut buf).unwrap_err();
        assert!(
            e.message
                .starts_with("frame 1, pixel (x 2, y 1): value 4096 exceeds the header's 12-bit"),
            "{e}"
        );
        // Higher side: the value sits in the top 12 bits.
        let h = parse_header(sixteen("Higher").as_bytes(), "d.cih").unwrap();
        let mut data = words([0xABC0, 0x0010, 0, 0, 0, 0, 0, 0]);
        data.extend(words([0; 8]));
        let mut r = MrawReader::new(Cursor::new(data), h, "d.mraw").unwrap();
        assert!(r.next_frame(&mut buf).unwrap());
        assert_eq!(&buf[..2], &[0xABC, 0x001]);
        // 8 bit: one byte a pixel.
        let eight = CIH
            .replace("Color Bit : 12", "Color Bit : 8")
            .replace("Depth : 12", "Depth : 8");
        let h = parse_header(eight.as_bytes(), "e.cih").unwrap();
        let data: Vec<u8> = (0..16).map(|i| i * 16).collect();
        let mut r = MrawReader::new(Cursor::new(data), h, "e.mraw").unwrap();
        assert!(r.next_frame(&mut buf).unwrap());
        assert_eq!(buf, (0..8).map(|i| i * 16).collect::<Vec<u16>>());
        assert!(r.next_frame(&mut buf).unwrap());
        assert_eq!(buf[0], 128);
    }

    #[test]
    fn refuses_unsupported_bit_depths() {
        let text = CIH.replace("Color Bit : 12", "Color Bit : 10");
        let e = parse_header(text.as_bytes(), "b.cih").unwrap_err();
        assert!(e.message.contains("unsupported bit depth 10"), "{e}");
    }
}
