//! Uniform states of the calibrated box: the members' background negatives and the distillation's
//! samples.

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

/// Uniform states of the box along the classifier's inputs (the other entries 0).
pub(crate) struct BoxSampler<'a> {
    /// Lower bounds, one per input.
    pub lo: &'a [f32],
    /// Upper bounds, one per input.
    pub hi: &'a [f32],
    /// Which state entries are drawn.
    pub inputs: &'a [usize],
    /// The state dimension.
    pub dim: usize,
}

impl BoxSampler<'_> {
    /// `n` states drawn uniformly from the box.
    pub fn draw(&self, n: usize, rng: &mut ChaCha8Rng) -> Vec<Vec<f32>> {
        (0..n)
            .map(|_| {
                let mut s = vec![0.0f32; self.dim];
                for (k, &i) in self.inputs.iter().enumerate() {
                    s[i] = if self.hi[k] > self.lo[k] {
                        rng.random_range(self.lo[k]..self.hi[k])
                    } else {
                        self.lo[k]
                    };
                }
                s
            })
            .collect()
    }
}

/// Per selected input, the smallest and largest value over `states`.
pub(crate) fn bounds(states: &[Vec<f32>], inputs: &[usize]) -> (Vec<f32>, Vec<f32>) {
    let mut lo = vec![f32::INFINITY; inputs.len()];
    let mut hi = vec![f32::NEG_INFINITY; inputs.len()];
    for s in states {
        for (k, &i) in inputs.iter().enumerate() {
            if s[i].is_finite() {
                lo[k] = lo[k].min(s[i]);
                hi[k] = hi[k].max(s[i]);
            }
        }
    }
    for k in 0..inputs.len() {
        if lo[k] > hi[k] {
            (lo[k], hi[k]) = (0.0, 0.0);
        }
    }
    (lo, hi)
}
