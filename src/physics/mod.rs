//! The pure physics core: no I/O, no async, no global state. Randomness comes in as a seed.
//!
//! Frames and signs (stated once, tested in `camera`): camera frame x right, y down, z forward
//! along the optical axis; image u = column (right), v = row (down); pixel (row i, column j)
//! has its centre at (u, v) = (j, i); the principal point is the image centre.

pub mod camera;
pub mod defaults;
pub mod design;
pub mod illumination;
pub mod motion;
pub mod pixel_aperture;
pub mod scenario;
pub mod vibration;
