//! A small progress-and-cancel handle shared between a computation and whoever watches it
//! (the CLI's progress bar, the service's progress writer and its cancel endpoint).

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

/// Returned by [`Progress::checkpoint`] once someone has asked the computation to stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("cancelled")]
pub struct Cancelled;

/// Cheap to clone; all clones see the same state. Atomics, not a mutex: the computation
/// writes often and must never block on a reader.
#[derive(Clone, Debug, Default)]
pub struct Progress {
    inner: Arc<Inner>,
}

#[derive(Debug, Default)]
struct Inner {
    /// Fraction done in 0..=1, stored as f64 bits.
    fraction_bits: AtomicU64,
    cancelled: AtomicBool,
}

impl Progress {
    pub fn new() -> Self {
        Self::default()
    }

    /// Records the fraction done (clamped to 0..=1).
    pub fn set(&self, fraction: f64) {
        let f = if fraction.is_finite() {
            fraction.clamp(0.0, 1.0)
        } else {
            0.0
        };
        self.inner
            .fraction_bits
            .store(f.to_bits(), Ordering::Relaxed);
    }

    pub fn fraction(&self) -> f64 {
        f64::from_bits(self.inner.fraction_bits.load(Ordering::Relaxed))
    }

    pub fn cancel(&self) {
        self.inner.cancelled.store(true, Ordering::Relaxed);
    }

    pub fn is_cancelled(&self) -> bool {
        self.inner.cancelled.load(Ordering::Relaxed)
    }

    /// Records progress and fails once cancel was requested: call it between units of work.
    pub fn checkpoint(&self, fraction: f64) -> Result<(), Cancelled> {
        self.set(fraction);
        if self.is_cancelled() {
            Err(Cancelled)
        } else {
            Ok(())
        }
    }
}
