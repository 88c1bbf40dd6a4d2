//! Pure readers and measurement: measured data in, flows and curves out. Readers take
//! `Read`/`Seek`, never paths, so the service and the CLI feed them the same way; `open` is
//! the one thin file-system edge.
//!
//! - [`frames`]: the frame-source trait every reader implements.
//! - [`npy`], [`photron`], [`images`]: `.npy`, Photron `.cih`/`.cihx` + `.mraw`, PNG/PGM.
//! - [`open`]: opens a record by path.
//! - [`poc`]: sub-pixel shift between frames (phase-only and cross-correlation).
//! - [`render`]: frames of a scenario as a camera records them.
//! - [`binary`], [`track`]: the paper's binary stages and the transmitter tracker.
//! - [`sampling`]: flows as a gyro slower than the camera (an IMU) reports them.

pub mod binary;
pub mod csv;
pub mod frames;
pub mod images;
pub mod npy;
pub mod open;
pub mod photron;
pub mod poc;
pub mod render;
pub mod sampling;
pub mod track;
