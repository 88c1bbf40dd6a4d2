//! Single-image decoders for a folder of frames: binary PGM (`P5`, 8 or 16 bit, big-endian as
//! the Netpbm spec says) and grayscale PNG (8 or 16 bit). Each returns (width, height, bit
//! depth, pixels).

use super::frames::{check_geometry, FrameError};

pub struct Image {
    pub width_px: usize,
    pub height_px: usize,
    pub bit_depth: u32,
    pub pixels: Vec<u16>,
}

/// Decodes a binary PGM (`P5`); comments (`#` to end of line) are allowed in the header.
pub fn decode_pgm(bytes: &[u8], file: &str) -> Result<Image, FrameError> {
    let err = |m: &str| FrameError::new(file, m.to_string());
    if !bytes.starts_with(b"P5") {
        return Err(err("not a binary PGM: it must start with P5"));
    }
    let mut pos = 2;
    let mut fields = [0usize; 3];
    for f in &mut fields {
        loop {
            while pos < bytes.len() && bytes[pos].is_ascii_whitespace() {
                pos += 1;
            }
            if pos < bytes.len() && bytes[pos] == b'#' {
                while pos < bytes.len() && bytes[pos] != b'\n' {
                    pos += 1;
                }
            } else {
                break;
            }
        }
        let start = pos;
        while pos < bytes.len() && bytes[pos].is_ascii_digit() {
            pos += 1;
        }
        *f = std::str::from_utf8(&bytes[start..pos])
            .ok()
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| err("malformed PGM header: expected width, height and maxval"))?;
    }
    // Exactly one whitespace byte separates the header from the pixels.
    pos += 1;
    let [width_px, height_px, maxval] = fields;
    check_geometry(file, width_px, height_px, 1)?;
    if maxval == 0 || maxval > 65535 {
        return Err(err("PGM maxval must lie in 1..=65535"));
    }
    let bytes_per_pixel = if maxval < 256 { 1 } else { 2 };
    let want = width_px * height_px * bytes_per_pixel;
    let data = bytes.get(pos.min(bytes.len())..).unwrap_or(&[]);
    if data.len() < want {
        return Err(FrameError::new(
            file,
            format!(
                "truncated: {width_px} x {height_px} px need {want} bytes of pixels, found {}",
                data.len()
            ),
        ));
    }
    let pixels = if bytes_per_pixel == 1 {
        data[..want].iter().map(|&b| b as u16).collect()
    } else {
        data[..want]
            .chunks_exact(2)
            .map(|c| u16::from_be_bytes([c[0], c[1]]))
            .collect()
    };
    let bit_depth = usize::BITS - maxval.leading_zeros();
    Ok(Image {
        width_px,
        height_px,
        bit_depth: bit_depth.max(8),
        pixels,
    })
}

/// Decodes a grayscale PNG of 8 or 16 bits (palette, colour and alpha are refused).
pub fn decode_png(bytes: &[u8], file: &str) -> Result<Image, FrameError> {
    let err = |m: String| FrameError::new(file, m);
    let mut decoder = png::Decoder::new(bytes);
    decoder.set_transformations(png::Transformations::IDENTITY);
    let mut reader = decoder
        .read_info()
        .map_err(|e| err(format!("not a readable PNG: {e}")))?;
    let info = reader.info();
    let (width_px, height_px) = (info.width as usize, info.height as usize);
    check_geometry(file, width_px, height_px, 1)?;
    if info.color_type != png::ColorType::Grayscale {
        return Err(err(format!(
            "colour type {:?}: frames must be grayscale",
            info.color_type
        )));
    }
    let bit_depth = match info.bit_depth {
        png::BitDepth::Eight => 8,
        png::BitDepth::Sixteen => 16,
        d => {
            return Err(err(format!(
                "unsupported bit depth {d:?}: frames must be 8 or 16 bit"
            )))
        }
    };
    let mut buf = vec![0; reader.output_buffer_size()];
    let out = reader
        .next_frame(&mut buf)
        .map_err(|e| err(format!("cannot decode: {e}")))?;
    let data = &buf[..out.buffer_size()];
    let pixels = if bit_depth == 8 {
        data.iter().map(|&b| b as u16).collect()
    } else {
        data.chunks_exact(2)
            .map(|c| u16::from_be_bytes([c[0], c[1]]))
            .collect()
    };
    Ok(Image {
        width_px,
        height_px,
        bit_depth,
        pixels,
    })
}

/// Encodes a binary PGM (for tests and exported renders).
pub fn encode_pgm(width_px: usize, height_px: usize, maxval: u16, pixels: &[u16]) -> Vec<u8> {
    let mut out = format!("P5\n{width_px} {height_px}\n{maxval}\n").into_bytes();
    for &p in pixels {
        if maxval < 256 {
            out.push(p as u8);
        } else {
            out.extend(p.to_be_bytes());
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pgm_round_trips_8_and_16_bit() {
        for maxval in [255u16, 4095] {
            let px: Vec<u16> = (0..12).map(|i| i * 300 % (maxval + 1)).collect();
            let img = decode_pgm(&encode_pgm(4, 3, maxval, &px), "f.pgm").unwrap();
            assert_eq!((img.width_px, img.height_px), (4, 3));
            assert_eq!(img.pixels, px);
            assert_eq!(img.bit_depth, if maxval == 255 { 8 } else { 12 });
        }
    }

    #[test]
    fn png_decodes_16_bit_grayscale() {
        let px: Vec<u16> = (0..6).map(|i| i * 10_000).collect();
        let mut bytes = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut bytes, 3, 2);
            enc.set_color(png::ColorType::Grayscale);
            enc.set_depth(png::BitDepth::Sixteen);
            let mut w = enc.write_header().unwrap();
            let data: Vec<u8> = px.iter().flat_map(|p| p.to_be_bytes()).collect();
            w.write_image_data(&data).unwrap();
        }
        let img = decode_png(&bytes, "f.png").unwrap();
        assert_eq!(img.pixels, px);
        assert_eq!(img.bit_depth, 16);
    }

    #[test]
    fn truncated_pgm_names_the_file() {
        let mut b = encode_pgm(4, 3, 255, &[0; 12]);
        b.truncate(b.len() - 2);
        let e = decode_pgm(&b, "f007.pgm").err().unwrap();
        assert!(e.to_string().starts_with("f007.pgm: truncated"), "{e}");
    }
}
