//! `road_impulses` {rate_hz, amplitude_px, axis}: bumps that kick the image by a fixed size,
//! seen as flows far in the tails (beyond `signatures::TAIL_SDS` robust sds) that the Gaussian
//! road term almost never produces. A run of consecutive tail flows counts as one event (one
//! kick, however many frames it spans). The rate is the excess event count over the null's per
//! second; the amplitude the events' mean size.

use super::flows::{Candidate, Evidence};
use super::model::{Effect, ImageAxis};
use super::signatures::{null_moments, Stats};

pub const SIGNATURES: [&str; 2] = ["tails_u", "tails_v"];

/// `null_count`: tail events the baseline expects over the same record.
pub fn fit(stats: &Stats, axis: ImageAxis, null_count: f64, duration_s: f64) -> Effect {
    let i = axis as usize;
    Effect::RoadImpulses {
        rate_hz: ((stats.tail_count[i] - null_count).max(0.0) / duration_s).max(0.0),
        amplitude_px: stats.tail_mean_abs_px[i],
        axis,
    }
}

pub fn assess(ev: &Evidence, axis: ImageAxis) -> Option<Candidate> {
    let i = axis as usize;
    let null: Vec<f64> = ev.null.iter().map(|s| s.tail_count[i]).collect();
    let (m, sd) = null_moments(&null, 0.0);
    // Counts: add the Poisson variance (and 1) so a null that never has a tail event does not
    // make one event significant.
    let z = (ev.data.tail_count[i] - m) / (sd * sd + m + 1.0).sqrt();
    let duration_s = ev.measured.du.len() as f64 / ev.fps;
    let effect = fit(ev.data, axis, m, duration_s);
    let Effect::RoadImpulses {
        rate_hz,
        amplitude_px,
        ..
    } = effect
    else {
        unreachable!("fit returns impulses")
    };
    let count = ev.data.tail_count[i];
    let runs = if count == 1.0 { "run" } else { "runs" };
    let cause = if count > m {
        format!("road impulses of about {amplitude_px:.2} px at {rate_hz:.1} per second")
    } else {
        "no more than the model's".to_string()
    };
    let evidence = format!(
        "{count} {runs} of d{} flows beyond {:.2} px ({} robust sds, at least 0.3 px) where {} gives {m:.1} (z = {z:.1}): \
         {cause}",
        axis.name(),
        super::signatures::tail_threshold(ev.data.robust_sd_px[i]),
        super::signatures::TAIL_SDS,
        // "the calibrated model", or it "with the speed exponent" when re-tested against that.
        ev.against.replacen("model's", "model", 1),
    );
    Some(Candidate {
        signature: SIGNATURES[i],
        effect: Some(effect),
        z,
        evidence,
    })
}
