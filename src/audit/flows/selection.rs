//! Step 4: model selection. An effect is claimed where its signature passes the BIC threshold
//! for its parameters; a signature that stands out without paying for its effect, or that no
//! effect explains, goes to `unexplained`; an effect the model cannot run with is not a cause.

use super::context::{Context, Scores};
use super::figures::signature_series;
use super::{Candidate, Evidence};
use crate::audit::model::{Effect, Model};
use crate::audit::{
    confidence, near_threshold_note, z_standard_error, z_threshold, AuditError, Finding,
    Unexplained, Z_CLAIM,
};

pub(super) struct Selection {
    pub findings: Vec<Finding>,
    pub unexplained: Vec<Unexplained>,
    /// The claimed effects, in the order of their candidates.
    pub effects: Vec<Effect>,
    /// The signatures behind `effects`, in the same order.
    pub claimed: Vec<&'static str>,
    /// The signatures of effects moved to `unexplained` because the model cannot run with them.
    pub out_of_domain: Vec<&'static str>,
}

impl Selection {
    /// What became of a signature: "claimed", "unexplained" or "not significant".
    pub fn status(&self, signature: &str) -> &'static str {
        if self.claimed.contains(&signature) {
            "claimed"
        } else if self.out_of_domain.contains(&signature)
            || self.unexplained.iter().any(|u| u.signature == signature)
        {
            "unexplained"
        } else {
            "not significant"
        }
    }
}

pub(super) fn select(candidates: &[Candidate], ev: &Evidence, m_null: usize) -> Selection {
    let n = ev.measured.du.len();
    let mut selection = Selection {
        findings: Vec::new(),
        unexplained: Vec::new(),
        effects: Vec::new(),
        claimed: Vec::new(),
        out_of_domain: Vec::new(),
    };
    let near =
        |z: f64, threshold: f64| near_threshold_note(z, threshold, m_null).unwrap_or_default();
    for c in candidates {
        match &c.effect {
            Some(e) if c.significant(n) => {
                let threshold = z_threshold(e.fitted_parameters(), n);
                selection.findings.push(Finding {
                    effect: e.name(),
                    confidence: confidence(c.z, e.fitted_parameters(), n, m_null),
                    params: e.params(),
                    evidence: format!("{}{}", c.evidence, near(c.z, threshold)),
                    z: c.z,
                    z_sd: z_standard_error(c.z, m_null),
                    signature: signature_series(e, ev),
                });
                selection.effects.push(e.clone());
                selection.claimed.push(c.signature);
            }
            // A signature that stands out but not by enough to pay for its effect's parameters
            // is reported, not dropped: the model misses something the record cannot yet name.
            Some(e) if c.z > Z_CLAIM => {
                let k = e.fitted_parameters();
                let threshold = z_threshold(k, n);
                selection.unexplained.push(Unexplained {
                    signature: c.signature,
                    z: c.z,
                    z_sd: z_standard_error(c.z, m_null),
                    evidence: format!(
                        "{}; but {} fits {k} parameters, which {n} flow pairs let it claim only \
                         past z = {threshold:.2} (the BIC penalty), so it is not claimed{}",
                        c.evidence,
                        e.name(),
                        near(c.z, threshold),
                    ),
                });
            }
            None if c.z > Z_CLAIM => selection.unexplained.push(Unexplained {
                signature: c.signature,
                z: c.z,
                z_sd: z_standard_error(c.z, m_null),
                evidence: format!("{}{}", c.evidence, near(c.z, Z_CLAIM)),
            }),
            _ => {}
        }
    }
    selection
}

/// The model with the selected effects, calibrated to the whole record, and its in-sample scores
/// (None without effects). An extension the model cannot run (an offset that leaves the image,
/// say, in its calibration or in any of its KL runs) is not a cause: the last claimed effect is
/// moved to `unexplained` as `model_domain` until the model runs.
pub(super) fn fit_extended(
    ctx: &Context,
    selection: &mut Selection,
) -> Result<(Model, Option<Scores>), AuditError> {
    let n = ctx.n();
    loop {
        let effects = &selection.effects;
        let fitted = ctx.calibrate(effects, 0..n).and_then(|model| {
            let scores = if effects.is_empty() {
                None
            } else {
                Some(ctx.kl(&model, |i| ctx.ext_seed(i), 0..n, true)?)
            };
            Ok((model, scores))
        });
        match fitted {
            Ok(fitted) => return Ok(fitted),
            Err(e) if effects.is_empty() || ctx.progress.is_cancelled() => return Err(e),
            Err(_) => {}
        }
        let e = selection.effects.pop().expect("not empty");
        selection.out_of_domain.extend(selection.claimed.pop());
        let pos = selection
            .findings
            .iter()
            .rposition(|f| f.effect == e.name())
            .expect("every effect has its finding");
        let f = selection.findings.remove(pos);
        selection.unexplained.push(Unexplained {
            signature: "model_domain",
            z: f.z,
            z_sd: f.z_sd,
            evidence: format!(
                "{}; but the fitted {} takes the model out of its domain, so it is not claimed",
                f.evidence, f.effect
            ),
        });
    }
}
