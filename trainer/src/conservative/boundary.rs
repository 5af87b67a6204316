//! Distillation samples along the verdict's boundary. Uniform samples of the box put few states
//! where the verdict changes, and the student's threshold then has to absorb its approximation error
//! there (it erodes, costing feasible space). Pairs of nearby states that the verdict judges
//! differently lie on both sides of the boundary: training on them as well pins the student's
//! boundary to the ensemble's.

use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::sampler::BoxSampler;

/// Candidate pairs drawn per boundary state wanted, at most.
const DRAWS_PER_STATE: usize = 50;

/// Up to `n` states within `step` (per input, a fraction of the box's width) of a verdict change,
/// each with its verdict: both states of every drawn pair (a uniform state and its uniform jitter)
/// that `is_feasible` judges differently. Fewer when the boundary is short; none for `n = 0`.
pub(crate) fn boundary_states(
    sampler: &BoxSampler<'_>,
    step: f32,
    n: usize,
    is_feasible: &(dyn Fn(&[f32]) -> bool + Sync),
    rng: &mut ChaCha8Rng,
) -> Vec<(Vec<f32>, bool)> {
    if n == 0 {
        return Vec::new();
    }
    let anchors = sampler.draw(n * DRAWS_PER_STATE / 2, rng);
    let pairs: Vec<(Vec<f32>, Vec<f32>)> = anchors
        .into_iter()
        .map(|a| {
            let mut b = a.clone();
            for (k, &i) in sampler.inputs.iter().enumerate() {
                let width = sampler.hi[k] - sampler.lo[k];
                b[i] = (a[i] + step * width * rng.random_range(-1.0f32..1.0))
                    .clamp(sampler.lo[k], sampler.hi[k]);
            }
            (a, b)
        })
        .collect();
    let verdicts: Vec<(bool, bool)> = pairs
        .par_iter()
        .map(|(a, b)| (is_feasible(a), is_feasible(b)))
        .collect();
    pairs
        .into_iter()
        .zip(verdicts)
        .filter(|(_, (fa, fb))| fa != fb)
        .flat_map(|((a, b), (fa, fb))| [(a, fa), (b, fb)])
        .take(n)
        .collect()
}
