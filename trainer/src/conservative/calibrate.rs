//! Calibration on held-out demonstration states: the bootstrap members' common threshold lowering and
//! the state-space margin.

use rayon::prelude::*;

use super::ensemble::{eroded, Cells, Ensemble};

/// Step and largest value of the margin search.
const MARGIN_STEP: f32 = 0.05;
const MARGIN_MAX: f32 = 2.0;

/// Calibrates the verdict on the held-out demonstration states (those of trajectories at least one
/// bootstrap member did not see): first a common lowering `δ ≥ 0` of the bootstrap members'
/// thresholds (from `logit(d)`) so that they keep at least `level` of the held-out states feasible,
/// then the largest margin (a multiple of [`MARGIN_STEP`], at most [`MARGIN_MAX`]) at which the whole
/// verdict — every member, eroded — still keeps `level` of them feasible.
///
/// With `cells` (a partition of the box into `per_axis` cells along each input), every cell that
/// holds at least [`min_cell_states`] held-out states then widens its own margin from that one, step
/// by step, for as long as doing so rejects none of *its* held-out states that the one margin keeps:
/// the verdict keeps exactly the held-out states it kept before, and where the members' boundary runs
/// far beyond the demonstrations (a wall they ride, with no negative near it) the cell's margin pulls
/// it back to them. (Calibrating each cell at `level` on its own states instead lets a cell give up
/// the 5 % of its states that form one path — a stretch of the circle — and erode through it.)
pub(crate) fn calibrate(
    ensemble: &mut Ensemble,
    held: &[&Vec<f32>],
    level: f32,
    cells: Option<(Vec<f32>, Vec<f32>, usize)>,
) {
    if held.is_empty() {
        return;
    }
    // The deployed verdict's score before calibration: the voters as they are, the bootstrap members
    // shifted by δ.
    let score = |p: &[f32], delta: f32| ensemble.score_shifted(p, delta);
    // δ: the smallest lowering that keeps `level` of the held-out states feasible, as far as the
    // bootstrap members are concerned (the voters — the plain model — are never lowered).
    let mut boot: Vec<f32> = held
        .par_iter()
        .map(|s| {
            ensemble
                .bootstrap()
                .iter()
                .map(|m| m.zeta.logit(s) - m.threshold)
                .fold(f32::INFINITY, f32::min)
        })
        .collect();
    let delta = (-calibrated_threshold(&mut boot, level)).max(0.0);
    let inputs = &ensemble.inputs;
    let kept = |states: &[&Vec<f32>], r: f32| -> usize {
        states
            .par_iter()
            .filter(|s| eroded(s, inputs, r, |p| score(p, delta)) > 0.0)
            .count()
    };
    let margin_of = |step: usize| step as f32 * MARGIN_STEP;
    // The largest margin step, from `from` up, at which at least `need` of `states` stay feasible.
    let largest_step = |states: &[&Vec<f32>], from: usize, need: usize| -> usize {
        let steps = (MARGIN_MAX / MARGIN_STEP).round() as usize;
        (from + 1..=steps)
            .take_while(|&i| kept(states, margin_of(i)) >= need)
            .last()
            .unwrap_or(from)
    };
    let need = (level as f64 * held.len() as f64).ceil() as usize;
    let from = largest_step(held, 0, need);
    let margin = margin_of(from);
    let cells = cells.map(|(lo, hi, per_axis)| {
        let mut cells = Cells {
            lo,
            hi,
            per_axis,
            margins: vec![margin; per_axis.pow(inputs.len() as u32)],
        };
        let mut members: Vec<Vec<&Vec<f32>>> = vec![Vec::new(); cells.margins.len()];
        for &s in held {
            members[cells.index(s, inputs)].push(s);
        }
        for (m, states) in cells.margins.iter_mut().zip(&members) {
            if states.len() >= min_cell_states(level) {
                *m = margin_of(largest_step(states, from, kept(states, margin)));
            }
        }
        cells
    });
    let voters = ensemble.voters;
    for m in ensemble.members.iter_mut().skip(voters) {
        m.threshold -= delta;
    }
    ensemble.margin = margin;
    ensemble.cells = cells;
}

/// The fewest held-out states a cell needs for a margin of its own: as many as the calibration level
/// needs to reject one of them (20 at 0.95), so that a cell's margin does not rest on a state or two.
fn min_cell_states(level: f32) -> usize {
    (1.0 / (1.0 - level as f64).max(1e-6)).ceil() as usize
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
