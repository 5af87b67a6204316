//! Calibration on held-out demonstration states: the bootstrap members' common threshold lowering and
//! the state-space margin.

use rayon::prelude::*;

use super::ensemble::{eroded, Ensemble};

/// Step and largest value of the margin search.
const MARGIN_STEP: f32 = 0.05;
const MARGIN_MAX: f32 = 2.0;

/// Calibrates the verdict on the held-out demonstration states (those of trajectories at least one
/// bootstrap member did not see): first a common lowering `δ ≥ 0` of the bootstrap members'
/// thresholds (from `logit(d)`) so that they keep at least `level` of the held-out states feasible,
/// then the largest margin (a multiple of [`MARGIN_STEP`], at most [`MARGIN_MAX`]) at which the whole
/// verdict — every member, eroded — still keeps `level` of them feasible.
pub(crate) fn calibrate(ensemble: &mut Ensemble, held: &[&Vec<f32>], level: f32) {
    if held.is_empty() {
        return;
    }
    let members = &ensemble.members;
    // The deployed verdict's score before calibration: member 0 as is, the others shifted by δ.
    let score = |p: &[f32], delta: f32| -> f32 {
        members
            .iter()
            .enumerate()
            .map(|(k, m)| m.zeta.logit(p) - m.threshold + if k == 0 { 0.0 } else { delta })
            .fold(f32::INFINITY, f32::min)
    };
    // δ: the smallest lowering that keeps `level` of the held-out states feasible, as far as the
    // bootstrap members are concerned (member 0, the plain model, is never lowered).
    let mut boot: Vec<f32> = held
        .par_iter()
        .map(|s| {
            members
                .iter()
                .skip(1)
                .map(|m| m.zeta.logit(s) - m.threshold)
                .fold(f32::INFINITY, f32::min)
        })
        .collect();
    let delta = (-calibrated_threshold(&mut boot, level)).max(0.0);
    let need = (level as f64 * held.len() as f64).ceil() as usize;
    let mut margin = 0.0;
    let steps = (MARGIN_MAX / MARGIN_STEP).round() as usize;
    for i in 1..=steps {
        let r = i as f32 * MARGIN_STEP;
        let kept = held
            .par_iter()
            .filter(|s| eroded(s, &ensemble.inputs, r, |p| score(p, delta)) > 0.0)
            .count();
        if kept < need {
            break;
        }
        margin = r;
    }
    for m in ensemble.members.iter_mut().skip(1) {
        m.threshold -= delta;
    }
    ensemble.margin = margin;
}

/// The largest logit threshold `t` with at least `level` of `held_out` strictly above it: the midpoint
/// between the `m`-th largest value (`m = ⌈level·n⌉`) and the next smaller one (or 1 below the
/// smallest).
pub fn calibrated_threshold(held_out: &mut [f32], level: f32) -> f32 {
    held_out.sort_by(|a, b| b.total_cmp(a));
    let n = held_out.len();
    if n == 0 {
        return f32::NEG_INFINITY;
    }
    let m = ((level as f64 * n as f64).ceil() as usize).clamp(1, n);
    let kept = held_out[m - 1];
    match held_out.get(m) {
        Some(&next) if next < kept => 0.5 * (kept + next),
        Some(_) => kept - 1e-3 * (1.0 + kept.abs()),
        None => kept - 1.0,
    }
}
