//! The PU decision threshold: `d = 0.5·f`, with `f` the label frequency.
//!
//! A labeled-vs-unlabeled classifier ζθ(s) ≈ Pr(l = 1 | s) = f·Pr(c = 1 | s) under the SCAR assumption,
//! so `Pr(c = 1 | s) > 0.5 ⇔ ζθ(s) > 0.5·f`: a state is infeasible when `ζθ(s) ≤ d`.

use serde::{Deserialize, Serialize};

use crate::validate::{require, OutOfRange};

/// How the label frequency `f` is obtained.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum LabelFrequency {
    /// A fixed `f` in (0, 1] — the user's belief about the constraint density (the paper's tables give `d`,
    /// i.e. `f = 2d`).
    Fixed(f32),
    /// Estimated each iteration as `max ζθ` over the demonstration states (Liu et al.'s estimator).
    Estimate(EstimateTag),
}

/// The spelling of the estimated variant in config files: `label_frequency = "max-demo"`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum EstimateTag {
    /// `f = max over demo states of ζθ(s)`.
    #[serde(rename = "max-demo")]
    MaxDemo,
}

impl LabelFrequency {
    /// The estimator `f = max_{s ∈ D} ζθ(s)`.
    pub const MAX_DEMO: LabelFrequency = LabelFrequency::Estimate(EstimateTag::MaxDemo);

    /// The label frequency for the current classifier, given ζθ on every demonstration state.
    /// An estimate over no states (or over NaNs only) falls back to `f = 1`.
    pub fn resolve(&self, demo_zetas: &[f32]) -> f32 {
        match *self {
            LabelFrequency::Fixed(f) => f,
            LabelFrequency::Estimate(EstimateTag::MaxDemo) => {
                let max = demo_zetas
                    .iter()
                    .copied()
                    .filter(|z| z.is_finite())
                    .fold(f32::NEG_INFINITY, f32::max);
                if max.is_finite() {
                    max
                } else {
                    1.0
                }
            }
        }
    }

    /// Checks that a fixed frequency lies in (0, 1].
    pub fn validate(&self) -> Result<(), OutOfRange> {
        match *self {
            LabelFrequency::Fixed(f) => require(
                f > 0.0 && f <= 1.0,
                "pu.label_frequency",
                "in (0, 1] or \"max-demo\"",
                f,
            ),
            LabelFrequency::Estimate(_) => Ok(()),
        }
    }
}

/// The decision threshold `d = 0.5·f`.
pub fn threshold(label_frequency: f32) -> f32 {
    0.5 * label_frequency
}

/// The PU verdict: `true` (infeasible) when `ζ ≤ d`. NaN counts as infeasible (fail-safe).
///
/// Training decides on ζ (the paper's rule, what the memory and the learned cost use); an exported
/// file decides on the logit, `logit > pucl_core::threshold_logit(d)` ([`pucl_core::is_feasible_logit`]),
/// the same verdict up to rounding at the boundary. Every logit-domain threshold in the trainer is
/// `pucl_core::threshold_logit`.
#[allow(clippy::neg_cmp_op_on_partial_ord)] // `!(ζ > d)` is what makes NaN infeasible
pub fn is_infeasible(zeta: f32, d: f32) -> bool {
    !(zeta > d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fixed_and_estimated_frequency() {
        assert_eq!(LabelFrequency::Fixed(0.4).resolve(&[0.9]), 0.4);
        assert_eq!(
            LabelFrequency::MAX_DEMO.resolve(&[0.2, 0.8, f32::NAN, 0.5]),
            0.8
        );
        assert_eq!(LabelFrequency::MAX_DEMO.resolve(&[]), 1.0);
        assert_eq!(threshold(0.4), 0.2);
    }

    #[test]
    fn verdict_is_fail_safe() {
        assert!(is_infeasible(0.2, 0.2));
        assert!(!is_infeasible(0.2001, 0.2));
        assert!(is_infeasible(f32::NAN, 0.2));
    }

    #[test]
    fn config_spellings() {
        #[derive(Deserialize)]
        struct C {
            label_frequency: LabelFrequency,
        }
        let c: C = toml::from_str("label_frequency = 0.4").unwrap();
        assert_eq!(c.label_frequency, LabelFrequency::Fixed(0.4));
        let c: C = toml::from_str("label_frequency = \"max-demo\"").unwrap();
        assert_eq!(c.label_frequency, LabelFrequency::MAX_DEMO);
        assert!(toml::from_str::<C>("label_frequency = \"max\"").is_err());
        assert!(LabelFrequency::Fixed(1.5).validate().is_err());
    }
}
