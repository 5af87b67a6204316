//! The MECL baseline (maximum-entropy constraint learning, Anwar et al. 2021) as its authors implement
//! it, with the policy learner of this project.
//!
//! Per constraint update, with `ζ_old` frozen at the start and `ε = 1e-5`, every epoch minimises
//!
//! `−mean_expert[log(ζ+ε)] + mean_nominal[w·log(ζ+ε)] + δ·(mean_expert[1−ζ] + mean_nominal[1−ζ])`
//!
//! over balanced minibatches, where the nominal data is *every* sampled trajectory (no policy filter,
//! no memory) and `w` is the per-trajectory importance weight `w_τ = M·∏r / Σ∏r` with
//! `r_t = (ζ_new+ε)/(ζ_old+ε)`. The update stops early once either KL estimate of the reference code
//! ([`importance_weights`]) exceeds `kl_target`.
//! The policy's cost is `1[ζ ≤ 0.5]`, as in the paper's comparison.

use burn::tensor::{activation, Tensor, TensorData};
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{updated, ConstraintLearner, LearnerState, Method, UpdateInput, UpdateOutput};
use crate::pu::classifier::TrainStats;
use crate::pu::{Classifier, FloatMlp};

/// MECL's own hyperparameters (the classifier's epochs, batch size and learning rate are shared).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MeclConfig {
    /// Regulariser weight δ on `1 − ζ` (the reference code's `cn_reg_coeff`; 0 there by default,
    /// 0.4–1 in the PU paper authors' sweeps).
    pub reg: f32,
    /// Early-stop bound on either KL estimate (the reference default; 2.5 in their Ant runs).
    pub kl_target: f32,
    /// ε inside the logarithms and ratios.
    pub epsilon: f32,
    /// Decision threshold of the learned constraint.
    pub threshold: f32,
    /// Hidden widths of ζθ for MECL runs (the paper's MECL columns differ from its PU columns);
    /// `None`: `classifier.hidden`.
    pub hidden: Option<Vec<usize>>,
    /// Learning rate of ζθ for MECL runs; `None`: `classifier.lr`.
    pub lr: Option<f64>,
    /// The policy's penalty weight for MECL runs; `None`: `ppo.penalty_weight`.
    pub penalty_weight: Option<f32>,
}

impl Default for MeclConfig {
    fn default() -> Self {
        MeclConfig {
            reg: 0.5,
            kl_target: 10.0,
            epsilon: 1e-5,
            threshold: 0.5,
            hidden: None,
            lr: None,
            penalty_weight: None,
        }
    }
}

/// The MECL learner.
#[derive(Clone, Debug)]
pub struct Mecl {
    /// Its hyperparameters.
    pub config: MeclConfig,
}

/// Per-trajectory importance weights `w_τ = M·∏r / (Σ∏r + ε)` and the two KL estimates of the
/// reference implementation, `mean_τ −log(∏r + ε)` and `mean_τ[(∏r − mean ∏r)·log(∏r + ε)] / mean ∏r`,
/// from the per-trajectory sums of `log r_t` (products are formed once, clamped to e^±700 so that
/// long trajectories cannot overflow).
pub fn importance_weights(log_ratio_sums: &[f64], eps: f64) -> (Vec<f64>, f64, f64) {
    let m = log_ratio_sums.len();
    if m == 0 {
        return (Vec::new(), 0.0, 0.0);
    }
    let prod: Vec<f64> = log_ratio_sums
        .iter()
        .map(|l| l.clamp(-700.0, 700.0).exp())
        .collect();
    let total: f64 = prod.iter().sum();
    let mean = total / m as f64;
    let forward = prod.iter().map(|p| -(p + eps).ln()).sum::<f64>() / m as f64;
    let reverse = prod
        .iter()
        .map(|p| (p - mean) * (p + eps).ln())
        .sum::<f64>()
        / m as f64
        / mean;
    (
        prod.iter().map(|p| m as f64 * p / (total + eps)).collect(),
        forward,
        reverse,
    )
}

/// `log(ζ + ε)` from the logit `z`, computed as `log(1+ε) + log σ(z) − log σ(z − log(ε/(1+ε)))`.
///
/// The same value as `log(sigmoid(z) + ε)`, but with a gradient where `sigmoid(z)` rounds to 1 in
/// f32 (logits above ≈ 17): computed the direct way, as the reference code does, the gradient is
/// exactly 0 there, so a network whose logits grow that large on the policy's states could never
/// lower them again.
fn log_zeta_eps(z: Tensor<2>, eps: f32) -> Tensor<2> {
    let c = (eps / (1.0 + eps)).ln();
    activation::log_sigmoid(z.clone()) - activation::log_sigmoid(z.sub_scalar(c)) + (1.0 + eps).ln()
}

impl ConstraintLearner for Mecl {
    fn method(&self) -> Method {
        Method::Mecl
    }

    fn update(
        &self,
        classifier: &mut Classifier,
        zeta: &FloatMlp,
        _state: &mut LearnerState,
        input: &UpdateInput<'_>,
        rng: &mut ChaCha8Rng,
    ) -> UpdateOutput {
        let cfg = &self.config;
        let eps = cfg.epsilon as f64;
        let nominal: Vec<Vec<f32>> = input
            .samples
            .iter()
            .flat_map(|t| t.states.iter().cloned())
            .collect();
        let traj_of: Vec<usize> = input
            .samples
            .iter()
            .enumerate()
            .flat_map(|(i, t)| std::iter::repeat_n(i, t.states.len()))
            .collect();
        let mut stats = TrainStats::default();
        if nominal.is_empty() || input.demo_states.is_empty() {
            return self.output(zeta.clone(), input, 0, stats);
        }
        let zeta_old: Vec<f64> = zeta.zetas(&nominal).into_iter().map(|z| z as f64).collect();
        let width = classifier.input_width();
        let pos = classifier.features(input.demo_states);
        let neg = classifier.features(&nominal);
        let (np, nn) = (input.demo_states.len(), nominal.len());
        let b = classifier.config().batch_size.max(1);
        let epochs = classifier.config().epochs;
        let steps_per_epoch = np.max(nn).div_ceil(b);
        let mut pos_order: Vec<usize> = (0..np).collect();
        let mut neg_order: Vec<usize> = (0..nn).collect();
        let mut weights = vec![1.0f64; input.samples.len()];
        for epoch in 0..epochs {
            if epoch > 0 {
                let current = classifier.to_float();
                let mut sums = vec![0.0f64; input.samples.len()];
                for ((s, &t), &old) in nominal.iter().zip(&traj_of).zip(&zeta_old) {
                    sums[t] += (current.zeta(s) as f64 + eps).ln() - (old + eps).ln();
                }
                let (w, forward_kl, reverse_kl) = importance_weights(&sums, eps);
                if forward_kl > cfg.kl_target as f64 || reverse_kl > cfg.kl_target as f64 {
                    break;
                }
                weights = w;
            }
            pos_order.shuffle(rng);
            neg_order.shuffle(rng);
            let (mut sum_e, mut sum_n) = (0.0f32, 0.0f32);
            for step in 0..steps_per_epoch {
                // Cycle through the smaller set so that every minibatch holds b of each.
                let pick = |order: &[usize]| -> Vec<usize> {
                    (0..b.min(order.len()))
                        .map(|j| order[(step * b + j) % order.len()])
                        .collect()
                };
                let ip = pick(&pos_order);
                let in_ = pick(&neg_order);
                let rows = |idx: &[usize], data: &[f32]| -> Vec<f32> {
                    idx.iter()
                        .flat_map(|&i| data[i * width..(i + 1) * width].iter().copied())
                        .collect()
                };
                let xp = rows(&ip, &pos);
                let xn = rows(&in_, &neg);
                let wn: Vec<f32> = in_.iter().map(|&i| weights[traj_of[i]] as f32).collect();
                let (bp, bn) = (ip.len(), in_.len());
                let (reg, e) = (cfg.reg, cfg.epsilon);
                let mut terms = (0.0, 0.0);
                let loss = classifier.gradient_step(|net, device| {
                    let xp = Tensor::<2>::from_data(TensorData::new(xp, [bp, width]), device);
                    let xn = Tensor::<2>::from_data(TensorData::new(xn, [bn, width]), device);
                    let wn = Tensor::<2>::from_data(TensorData::new(wn, [bn, 1]), device);
                    let le = net.forward(xp);
                    let ln = net.forward(xn);
                    let expert = log_zeta_eps(le.clone(), e).mean().neg();
                    let nominal = log_zeta_eps(ln.clone(), e).mul(wn).mean();
                    // 1 − ζ = σ(−logit), which keeps its gradient where ζ rounds to 1.
                    let regulariser = (activation::sigmoid(le.neg()).mean()
                        + activation::sigmoid(ln.neg()).mean())
                    .mul_scalar(reg);
                    terms = (
                        expert.clone().into_scalar::<f32>(),
                        nominal.clone().into_scalar::<f32>(),
                    );
                    expert + nominal + regulariser
                });
                debug_assert!(loss.is_finite());
                sum_e += terms.0;
                sum_n += terms.1;
                stats.steps += 1;
            }
            stats.positive_loss = sum_e / steps_per_epoch as f32;
            stats.negative_loss = sum_n / steps_per_epoch as f32;
        }
        let zeta = updated(classifier, zeta, &stats);
        self.output(zeta, input, nn, stats)
    }

    fn threshold(&self, _zeta: &FloatMlp, _demo_states: &[Vec<f32>]) -> (f32, f32) {
        (2.0 * self.config.threshold, self.config.threshold)
    }
}

impl Mecl {
    fn output(
        &self,
        zeta: FloatMlp,
        input: &UpdateInput<'_>,
        negatives: usize,
        stats: TrainStats,
    ) -> UpdateOutput {
        let d = self.config.threshold;
        UpdateOutput {
            zeta,
            f: 2.0 * d,
            d,
            used_trajectories: input.samples.len(),
            negative_states: negatives,
            negatives: Vec::new(),
            stats,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_zeta_eps_matches_the_direct_form() {
        let device = crate::backend::device();
        let z = [-40.0f32, -12.0, -3.0, 0.0, 2.5, 9.0, 30.0];
        let t = Tensor::<2>::from_data(TensorData::new(z.to_vec(), [z.len(), 1]), &device);
        let got = log_zeta_eps(t, 1e-5)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        for (&z, g) in z.iter().zip(got) {
            let want = ((1.0 / (1.0 + (-(z as f64)).exp())) + 1e-5).ln();
            assert!((g as f64 - want).abs() < 1e-4, "z = {z}: {g} vs {want}");
        }
    }

    #[test]
    fn importance_weights_are_normalised_and_kl_is_zero_without_change() {
        let (w, fwd, rev) = importance_weights(&[0.0, 0.0, 0.0], 0.0);
        assert_eq!(w, vec![1.0, 1.0, 1.0]);
        assert_eq!((fwd, rev), (0.0, 0.0));
        // A trajectory made e² times likelier gets e² times the weight of the other.
        let (w, fwd, rev) = importance_weights(&[2.0, 0.0], 0.0);
        let e2 = 2f64.exp();
        assert!(
            (w[0] - 2.0 * e2 / (1.0 + e2)).abs() < 1e-12
                && (w.iter().sum::<f64>() - 2.0).abs() < 1e-12
        );
        assert!((fwd + 1.0).abs() < 1e-12 && rev > 0.0);
        // No overflow on long trajectories; a collapsed trajectory's KL term is bounded by −log ε.
        let (w, fwd, _) = importance_weights(&[1000.0, -1000.0], 1e-5);
        assert!(w.iter().all(|x| x.is_finite()) && (w[0] - 2.0).abs() < 1e-9);
        assert!(fwd.is_finite());
    }
}
