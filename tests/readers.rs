//! The frame readers on real Photron records and on random bytes.
//!
//! Expected values were computed once, independently of occsim, by a short plain-Python script
//! that unpacks the .mraw bytes by the rules in tests/data/photron/README.md (12-bit: p0 = b0<<4 |
//! b1>>4, p1 = (b1&15)<<8 | b2; 16-bit: little-endian words) and sums each chosen frame.

use std::io::Cursor;
use std::path::Path;

use occsim::measure::frames::FrameSource;
use occsim::measure::npy::NpyReader;
use occsim::measure::open::open_frames;
use occsim::measure::photron::{parse_header, MrawReader};
use proptest::prelude::*;

fn data(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/photron")
        .join(name)
}

fn frame_sums(src: &mut dyn FrameSource) -> Vec<u64> {
    let mut buf = Vec::new();
    let mut sums = Vec::new();
    while src.next_frame(&mut buf).unwrap() {
        sums.push(buf.iter().map(|&p| p as u64).sum());
    }
    sums
}

#[test]
fn ball_12bit_decodes_to_independently_computed_sums() {
    let mut src = open_frames(&data("ball_12bit.cihx")).unwrap();
    let info = src.info();
    assert_eq!(
        (info.width_px, info.height_px, info.frames, info.bit_depth),
        (384, 384, 15, 12)
    );
    assert_eq!(info.record_rate_hz, Some(30_000.0));
    let sums = frame_sums(src.as_mut());
    assert_eq!(sums.len(), 15);
    assert_eq!(sums[0], 515_377_976);
    assert_eq!(sums[7], 515_125_840);
    assert_eq!(sums[14], 514_949_581);
}

#[test]
fn beam_16bit_decodes_to_independently_computed_sums() {
    let mut src = open_frames(&data("beam.cihx")).unwrap();
    let info = src.info();
    assert_eq!(
        (info.width_px, info.height_px, info.frames, info.bit_depth),
        (1024, 80, 4, 12)
    );
    let mut buf = Vec::new();
    assert!(src.next_frame(&mut buf).unwrap());
    assert_eq!(&buf[..3], &[76, 83, 79]);
    assert_eq!(buf[40 * 1024 + 500], 1076);
    assert_eq!(buf.iter().map(|&p| p as u64).sum::<u64>(), 62_998_095);
    let rest = frame_sums(src.as_mut());
    assert_eq!(rest[2], 63_477_990);
}

#[test]
fn text_header_parses_and_its_missing_mraw_is_named() {
    let bytes = std::fs::read(data("sample_60k_16bit.cih")).unwrap();
    let h = parse_header(&bytes, "sample_60k_16bit.cih").unwrap();
    assert_eq!(
        (
            h.width_px,
            h.height_px,
            h.frames,
            h.storage_bits,
            h.effective_bits
        ),
        (896, 368, 12, 16, 12)
    );
    assert_eq!(h.record_rate_hz, Some(60_000.0));
    let e = open_frames(&data("sample_60k_16bit.cih")).err().unwrap();
    assert!(
        e.message.contains("sample_60k_16bit.mraw") && e.message.contains("missing"),
        "{e}"
    );
}

#[test]
fn truncated_mraw_names_the_file_and_the_frame_count() {
    let header = std::fs::read(data("ball_12bit.cihx")).unwrap();
    let h = parse_header(&header, "ball_12bit.cihx").unwrap();
    let mraw = std::fs::read(data("ball_12bit.mraw")).unwrap();
    let cut = mraw[..mraw.len() - 1000].to_vec();
    let e = MrawReader::new(Cursor::new(cut), h, "ball_12bit.mraw")
        .err()
        .unwrap();
    assert_eq!(e.file, "ball_12bit.mraw");
    assert!(
        e.message.contains("15 frames") && e.message.contains("14 whole frames"),
        "{e}"
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn npy_reader_never_panics_on_random_bytes(bytes in prop::collection::vec(any::<u8>(), 0..400), keep_magic in any::<bool>()) {
        let mut b = bytes;
        if keep_magic && b.len() > 10 {
            b[..8].copy_from_slice(b"\x93NUMPY\x01\x00");
        }
        if let Ok(mut r) = NpyReader::new(Cursor::new(b), "fuzz.npy") {
            let mut buf = Vec::new();
            while let Ok(true) = r.next_frame(&mut buf) {}
        }
    }

    #[test]
    fn photron_header_and_mraw_never_panic_on_random_bytes(
        header in prop::collection::vec(any::<u8>(), 0..300),
        w in 0usize..9, h in 0usize..9, frames in 0usize..4, bits in prop::sample::select(vec![8u32, 10, 12, 16, 99]),
        mraw in prop::collection::vec(any::<u8>(), 0..300),
    ) {
        let _ = parse_header(&header, "fuzz.cih");
        let text = format!("Total Frame : {frames}\nImage Width : {w}\nImage Height : {h}\nColor Bit : {bits}\n");
        if let Ok(hd) = parse_header(text.as_bytes(), "fuzz.cih") {
            if let Ok(mut r) = MrawReader::new(Cursor::new(mraw), hd, "fuzz.mraw") {
                let mut buf = Vec::new();
                while let Ok(true) = r.next_frame(&mut buf) {}
            }
        }
    }

    #[test]
    fn image_decoders_never_panic_on_random_bytes(bytes in prop::collection::vec(any::<u8>(), 0..300)) {
        let _ = occsim::measure::images::decode_png(&bytes, "fuzz.png");
        let mut p = b"P5 3 2 255\n".to_vec();
        p.extend(&bytes);
        let _ = occsim::measure::images::decode_pgm(&p, "fuzz.pgm");
        let _ = occsim::measure::images::decode_pgm(&bytes, "fuzz.pgm");
    }
}
