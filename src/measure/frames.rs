//! Frame sources: a record read one frame at a time, never whole. Every reader decodes into a
//! caller's `u16` buffer (row-major, `width_px * height_px` pixels, row 0 at the top) so a
//! tracker allocates once per record, not once per frame.

use std::io::{self, Read, Seek, SeekFrom};

/// What a reader knows about a record before decoding any frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameInfo {
    pub width_px: usize,
    pub height_px: usize,
    pub frames: usize,
    /// Significant bits per pixel (8, 12 or 16): values lie in 0..2^bit_depth.
    pub bit_depth: u32,
    /// The record rate when the file states one (Photron headers do).
    pub record_rate_hz: Option<f64>,
}

impl FrameInfo {
    pub fn pixels(&self) -> usize {
        self.width_px * self.height_px
    }

    /// The brightest value a pixel can hold.
    pub fn full_scale(&self) -> u16 {
        ((1u32 << self.bit_depth) - 1) as u16
    }
}

/// A reading failure, naming the file (or stream) and what is wrong with it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}: {message}")]
pub struct FrameError {
    pub file: String,
    pub message: String,
}

impl FrameError {
    pub fn new(file: &str, message: impl Into<String>) -> Self {
        Self {
            file: file.to_string(),
            message: message.into(),
        }
    }
}

/// Largest frame any reader accepts (64 Mpx): a corrupt header must not make us allocate
/// gigabytes.
pub const PIXELS_MAX: usize = 1 << 26;

/// Largest record length accepted from a header.
pub const FRAMES_MAX: usize = 100_000_000;

/// A record decoded frame by frame, in order.
pub trait FrameSource {
    fn info(&self) -> FrameInfo;

    /// Decodes the next frame into `out` (resized to `info().pixels()`); `Ok(false)` after the
    /// last frame.
    fn next_frame(&mut self, out: &mut Vec<u16>) -> Result<bool, FrameError>;

    /// As [`FrameSource::next_frame`] but only rows `rows` must be decoded; the other rows of
    /// `out` may hold anything. A tracker that needs only its window's band calls this, so a
    /// reader that can seek skips the rest of the frame; by default the whole frame is
    /// decoded.
    fn next_frame_rows(
        &mut self,
        out: &mut Vec<u16>,
        rows: std::ops::Range<usize>,
    ) -> Result<bool, FrameError> {
        let _ = rows;
        self.next_frame(out)
    }
}

/// Checks that a header's geometry is sane before anything is allocated from it.
pub(crate) fn check_geometry(
    file: &str,
    width_px: usize,
    height_px: usize,
    frames: usize,
) -> Result<(), FrameError> {
    if width_px == 0 || height_px == 0 {
        return Err(FrameError::new(
            file,
            format!("frame size {width_px} x {height_px} px has no pixels"),
        ));
    }
    if width_px.saturating_mul(height_px) > PIXELS_MAX {
        return Err(FrameError::new(
            file,
            format!("frame size {width_px} x {height_px} px exceeds {PIXELS_MAX} pixels"),
        ));
    }
    if frames == 0 {
        return Err(FrameError::new(file, "the record holds zero frames"));
    }
    if frames > FRAMES_MAX {
        return Err(FrameError::new(
            file,
            format!("{frames} frames exceed {FRAMES_MAX}"),
        ));
    }
    Ok(())
}

/// The length of a seekable stream, restoring its position.
pub(crate) fn stream_len<R: Seek>(r: &mut R, file: &str) -> Result<u64, FrameError> {
    let io = |e: io::Error| FrameError::new(file, format!("cannot seek: {e}"));
    let here = r.stream_position().map_err(io)?;
    let end = r.seek(SeekFrom::End(0)).map_err(io)?;
    r.seek(SeekFrom::Start(here)).map_err(io)?;
    Ok(end)
}

/// Checks that `data_bytes` of pixel data after the header hold exactly `frames` frames.
pub(crate) fn check_data_len(
    file: &str,
    data_bytes: u64,
    frame_bytes: u64,
    frames: usize,
) -> Result<(), FrameError> {
    let want = frame_bytes.saturating_mul(frames as u64);
    if data_bytes < want {
        let whole = data_bytes / frame_bytes;
        return Err(FrameError::new(
            file,
            format!(
                "truncated: the header promises {frames} frames of {frame_bytes} bytes ({want} bytes) but the data holds {data_bytes} bytes ({whole} whole frames)"
            ),
        ));
    }
    if data_bytes > want {
        return Err(FrameError::new(
            file,
            format!(
                "inconsistent: {data_bytes} bytes of pixel data where the header's {frames} frames of {frame_bytes} bytes make {want}"
            ),
        ));
    }
    Ok(())
}

/// Reads exactly `buf.len()` bytes, naming the frame on failure.
pub(crate) fn read_frame_bytes<R: Read>(
    r: &mut R,
    buf: &mut [u8],
    file: &str,
    frame: usize,
) -> Result<(), FrameError> {
    r.read_exact(buf)
        .map_err(|e| FrameError::new(file, format!("cannot read frame {frame}: {e}")))
}

/// A record already in memory (rendered frames, tests).
pub struct MemoryFrames {
    info: FrameInfo,
    frames: Vec<Vec<u16>>,
    next: usize,
}

impl MemoryFrames {
    /// Frames of equal size `width_px * height_px`; panics otherwise (a programming error).
    pub fn new(width_px: usize, height_px: usize, bit_depth: u32, frames: Vec<Vec<u16>>) -> Self {
        assert!(frames.iter().all(|f| f.len() == width_px * height_px));
        Self {
            info: FrameInfo {
                width_px,
                height_px,
                frames: frames.len(),
                bit_depth,
                record_rate_hz: None,
            },
            frames,
            next: 0,
        }
    }
}

impl FrameSource for MemoryFrames {
    fn info(&self) -> FrameInfo {
        self.info
    }

    fn next_frame(&mut self, out: &mut Vec<u16>) -> Result<bool, FrameError> {
        let Some(f) = self.frames.get(self.next) else {
            return Ok(false);
        };
        out.clear();
        out.extend_from_slice(f);
        self.next += 1;
        Ok(true)
    }
}
