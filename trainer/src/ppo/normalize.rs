//! Running mean and variance (the parallel update of Chan et al., as in gym's `RunningMeanStd`).

use serde::{Deserialize, Serialize};

/// Running per-entry mean and variance of a stream of vectors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunningMeanStd {
    /// Mean of each entry.
    pub mean: Vec<f64>,
    /// Variance of each entry.
    pub var: Vec<f64>,
    /// Number of samples seen (starts at a tiny value, as gym's does, so the first update dominates).
    pub count: f64,
}

impl RunningMeanStd {
    /// Statistics of `dim`-vectors: mean 0, variance 1.
    pub fn new(dim: usize) -> Self {
        RunningMeanStd {
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
            count: 1e-4,
        }
    }

    /// Folds in a flat batch of `dim`-vectors.
    pub fn update(&mut self, batch: &[f32]) {
        let dim = self.mean.len();
        let n = batch.len() / dim;
        if n == 0 {
            return;
        }
        for j in 0..dim {
            let column = batch.iter().skip(j).step_by(dim).map(|&v| v as f64);
            let b_mean = column.clone().sum::<f64>() / n as f64;
            let b_var = column.map(|v| (v - b_mean) * (v - b_mean)).sum::<f64>() / n as f64;
            let delta = b_mean - self.mean[j];
            let total = self.count + n as f64;
            let m2 = self.var[j] * self.count
                + b_var * n as f64
                + delta * delta * self.count * n as f64 / total;
            self.mean[j] += delta * n as f64 / total;
            self.var[j] = m2 / total;
        }
        self.count += n as f64;
    }

    /// Normalises a flat batch in place: `clamp((v − mean) / sqrt(var + 1e-8), −clip, clip)`.
    pub fn normalize(&self, batch: &mut [f32], clip: f32) {
        let dim = self.mean.len();
        for row in batch.chunks_exact_mut(dim) {
            for (j, v) in row.iter_mut().enumerate() {
                let z = (*v as f64 - self.mean[j]) / (self.var[j] + 1e-8).sqrt();
                *v = (z as f32).clamp(-clip, clip);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::RunningMeanStd;

    #[test]
    fn matches_batch_statistics() {
        let mut r = RunningMeanStd::new(2);
        r.update(&[1.0, 10.0, 3.0, 10.0]);
        r.update(&[5.0, 40.0]);
        assert!((r.mean[0] - 3.0).abs() < 1e-3 && (r.mean[1] - 20.0).abs() < 1e-3);
        assert!((r.var[0] - 8.0 / 3.0).abs() < 1e-3 && (r.var[1] - 200.0).abs() < 0.1);
        let mut x = [3.0, 20.0];
        r.normalize(&mut x, 10.0);
        assert!(x[0].abs() < 1e-3 && x[1].abs() < 1e-3);
    }
}
