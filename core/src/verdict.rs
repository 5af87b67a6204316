//! The verdict: a state is feasible when `ζθ(s) = sigmoid(logit) > d`, i.e. when `logit > logit(d)`.
//!
//! One definition of `logit(d)` for the whole project: [`threshold_logit`] (computed in f64, the same
//! bits on every target), and one comparison, [`is_feasible_logit`] (strict `>`, NaN infeasible). The
//! f32 path of [`ConstraintModel`](crate::ConstraintModel) decides with them; the int8 path compares its
//! output accumulator `A` with the integer threshold `T` (`threshold_int_of`): `A ≥ T ⇔ A·ℓ > λ`
//! exactly, with `λ` the f64 logit that [`threshold_logit`] rounds to f32. Also here: [`VerdictInfo`],
//! the file's record of how the verdict was made conservative.

use crate::format::{is_ratio, LANE_LIMIT, MAX_MEMBERS};

/// `logit(d) = ln(d / (1 − d))` of the PU threshold `d`, in the logit domain: a state is feasible iff
/// its logit is `>` this value (see [`is_feasible_logit`]).
///
/// Computed in f64 (`d` widened, one f64 division, the `libm` crate's `log`, a pure-software port of
/// musl's, so the same bits on every target) and rounded to f32 once. `d` outside `(0, 1)` gives
/// `±∞` or NaN; every model that loads has `d ∈ (0, 1)` and a finite `threshold_logit(d)`. This is
/// [`ConstraintModel::logit_threshold`](crate::ConstraintModel::logit_threshold).
pub fn threshold_logit(d: f32) -> f32 {
    logit_f64(d) as f32
}

/// The verdict on a logit: `logit > threshold_logit` (strict: a logit exactly at the threshold is
/// infeasible, as `ζθ(s) ≤ d` is). A NaN logit (or threshold) is **infeasible**.
///
/// `threshold_logit` is [`threshold_logit`]`(d)`; the f32 path of
/// [`ConstraintModel::check`](crate::ConstraintModel::check) decides with this function.
#[inline]
pub fn is_feasible_logit(logit: f32, threshold_logit: f32) -> bool {
    // `>` is false when either side is NaN.
    logit > threshold_logit
}

/// How the verdict in a file was made conservative (since format v4).
///
/// The trainer's conservative verdict is an ensemble of `members` independently trained classifiers, each
/// with a threshold calibrated on held-out demonstration states, distilled into the one network the file
/// holds; this record is what the trainer measured. It describes the file and changes no verdict.
///
/// Valid records ([`is_valid`](Self::is_valid); the encoder and the loader reject others): `members ≤`
/// [`MAX_MEMBERS`]; `members = 0` (a plain model) with all three fractions NaN; `calibration` in
/// `(0, 1]` or NaN; `held_out_feasible` and `spread` in `[0, 1]` or NaN. NaN means unknown (note that a
/// record holding NaN does not compare equal to itself with `==`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VerdictInfo {
    /// Ensemble members the exported network was distilled from (0: a plain, single model).
    pub members: u16,
    /// Fraction of held-out demonstration states each member was calibrated to keep feasible (NaN: unknown).
    pub calibration: f32,
    /// Fraction of held-out demonstration states the distilled verdict calls feasible (NaN: unknown).
    pub held_out_feasible: f32,
    /// Fraction of sampled states of the calibrated box where the members disagree (NaN: unknown).
    pub spread: f32,
}

impl VerdictInfo {
    /// A plain model: no ensemble (`members = 0`), every fraction NaN.
    pub const PLAIN: VerdictInfo = VerdictInfo {
        members: 0,
        calibration: f32::NAN,
        held_out_feasible: f32::NAN,
        spread: f32::NAN,
    };

    /// Whether the format admits this record (see [`VerdictInfo`]).
    pub fn is_valid(&self) -> bool {
        let calibration =
            self.calibration.is_nan() || (self.calibration > 0.0 && self.calibration <= 1.0);
        let plain_is_empty = self.members != 0
            || (self.calibration.is_nan()
                && self.held_out_feasible.is_nan()
                && self.spread.is_nan());
        self.members <= MAX_MEMBERS
            && plain_is_empty
            && calibration
            && is_ratio(self.held_out_feasible)
            && is_ratio(self.spread)
    }
}

/// `λ = ln(d / (1 − d))` in f64: `d` widened to f64, one f64 division, the `libm` crate's `log`
/// (a pure-software port of musl's; the same bits on every target). The int8 threshold is defined with it.
pub(crate) fn logit_f64(d: f32) -> f64 {
    let d = d as f64;
    libm::log(d / (1.0 - d))
}

/// An int8 model's logit scale `ℓ` is admissible: finite, `> 0`, and `ℓ · 2^23` finite in f32 (so that
/// [`logit`](crate::ConstraintModel::logit) `= A·ℓ` is finite for every accumulator `|A| < 2^23`).
pub(crate) fn logit_scale_ok(ls: f32) -> bool {
    ls.is_finite() && ls > 0.0 && (ls * LANE_LIMIT as f32).is_finite()
}

/// The integer threshold `T` of an int8 model with threshold `d ∈ (0, 1)` and logit scale `ℓ`: the
/// smallest integer `t` with `t·ℓ > λ` (`λ` = [`logit_f64`]`(d)`, products exact in f64), clamped to
/// `[−2^23, 2^23]`. Since every accumulator satisfies `|A| < 2^23`, `A ≥ T ⇔ A·ℓ > λ` exactly (the
/// clamp changes no verdict). `None` when `d` or `ℓ` is not admissible.
pub(crate) fn threshold_int_of(d: f32, ls: f32) -> Option<i32> {
    if !(d > 0.0 && d < 1.0 && logit_scale_ok(ls)) {
        return None;
    }
    let (l, s) = (logit_f64(d), ls as f64);
    if !l.is_finite() {
        return None;
    }
    let lim = LANE_LIMIT as f64;
    // `l / s` is finite (|l| < 20, s ≥ 2^-149) and within 1 of the exact quotient where it matters;
    // the steps below make `t` exact. For |t| ≤ 2^23 + 8, `t·s` (24-bit × 24-bit) is exact in f64.
    let mut t = (libm::floor(l / s) + 1.0).clamp(-lim - 2.0, lim + 2.0);
    for _ in 0..4 {
        if (t - 1.0) * s > l {
            t -= 1.0;
        } else if t * s <= l {
            t += 1.0;
        }
    }
    Some(t.clamp(-lim, lim) as i32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn threshold_logit_is_the_f64_logit_rounded_once() {
        assert_eq!(threshold_logit(0.5), 0.0);
        for d in [0.25f32, 0.1, 0.3, 0.45, 0.9, 1e-6, 0.999_999] {
            let want = libm::log(d as f64 / (1.0 - d as f64)) as f32;
            assert_eq!(threshold_logit(d).to_bits(), want.to_bits(), "{d}");
        }
        assert!((threshold_logit(0.25) - libm::logf(1.0 / 3.0)).abs() < 1e-6);
        assert_eq!(threshold_logit(0.0), f32::NEG_INFINITY);
        assert_eq!(threshold_logit(1.0), f32::INFINITY);
        assert!(threshold_logit(f32::NAN).is_nan());
    }

    #[test]
    fn the_verdict_is_strict_and_nan_is_infeasible() {
        let t = threshold_logit(0.25);
        assert!(is_feasible_logit(t + 1e-3, t));
        assert!(!is_feasible_logit(t, t));
        assert!(!is_feasible_logit(t - 1e-3, t));
        assert!(!is_feasible_logit(f32::NAN, t));
        assert!(!is_feasible_logit(1.0, f32::NAN));
        assert!(is_feasible_logit(f32::INFINITY, t));
        assert!(!is_feasible_logit(f32::NEG_INFINITY, t));
    }

    #[test]
    fn the_integer_threshold_is_the_same_verdict() {
        // A ≥ T ⇔ A·ℓ > λ, checked around T for a few thresholds and scales.
        for d in [0.25f32, 0.5, 0.1, 0.77] {
            for ls in [1e-3f32, 0.0123, 0.5, 3.0] {
                let t = threshold_int_of(d, ls).unwrap();
                let lambda = logit_f64(d);
                for a in t - 3..=t + 3 {
                    assert_eq!(a >= t, a as f64 * ls as f64 > lambda, "{d} {ls} {a}");
                }
            }
        }
        assert_eq!(threshold_int_of(0.0, 1.0), None);
        assert_eq!(threshold_int_of(0.5, 0.0), None);
    }
}
