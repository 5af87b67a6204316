//! The PPO loss of one minibatch and its gradient with respect to the networks' outputs (the policy
//! mean, the value and the log standard deviation), computed on the host.
//!
//! The update backpropagates these gradients through the networks with burn's autodiff (a surrogate
//! `Σ mean·g_mean + Σ value·g_value + Σ log_std·g_log_std`, see `Ppo::learn`) instead of recording the
//! loss's thirty-odd elementwise steps in the autodiff graph: at 64 samples the graph's per-op cost
//! is what the update spends its time on (`trainer/README.md`). The gradient is the one burn's
//! backward of the loss would deliver, bit for bit: every elementwise step below is the float
//! operation burn's backward performs, in its order, and the sums over the minibatch are burn's own
//! (the backend's `sum`, `sum_dim` and `mean` on host data; a sum of two entries, which rounds the
//! same in any order, on the host); tests compare the two on random minibatches.
//!
//! The loss (CleanRL's `ppo_continuous_action.py`, as before): with `z = (a − μ)·e^{−log σ}`,
//! `log π = Σ_d −½ z_d² − Σ_d log σ_d − ½ D ln 2π`, `ρ = exp(log π − log π_old)`, the clipped
//! surrogate `mean(max(−A·ρ, −A·clip(ρ, 1 ± ε)))`, the value loss `½ mean((V − R)²)` and the entropy
//! `Σ_d (log σ_d + ½(1 + ln 2π))`; `loss = pg − c_e·entropy + c_v·v`.

use burn::tensor::{Tensor, TensorData};

use crate::backend;

/// `ln 2π`.
pub const LN_2PI: f32 = 1.837_877_1;

/// One minibatch: the networks' outputs and the rollout's data, `m` samples of `a` action entries.
#[derive(Clone, Copy, Debug)]
pub struct LossInput<'a> {
    /// The policy mean, `m × a` row-major.
    pub mean: &'a [f32],
    /// The value estimates, `m`.
    pub value: &'a [f32],
    /// The log standard deviation, `a`.
    pub log_std: &'a [f32],
    /// The actions taken, `m × a`.
    pub actions: &'a [f32],
    /// Their log-probabilities under the rollout's policy, `m`.
    pub old_logp: &'a [f32],
    /// The (normalised) advantages, `m`.
    pub adv: &'a [f32],
    /// The returns, `m`.
    pub returns: &'a [f32],
    /// The clip coefficient ε, the entropy and the value coefficients.
    pub clip_coef: f32,
    pub ent_coef: f32,
    pub vf_coef: f32,
}

/// The loss's parts (forward values, as burn computes them) and its gradient.
#[derive(Clone, Debug, PartialEq)]
pub struct LossGrad {
    /// The clipped surrogate, the value loss and the entropy.
    pub pg_loss: f32,
    pub v_loss: f32,
    pub entropy: f32,
    /// `log π − log π_old` per sample (the diagnostics' KL and clip fraction).
    pub log_ratio: Vec<f32>,
    /// `∂loss/∂mean` (`m × a`), `∂loss/∂value` (`m`), `∂loss/∂log_std` (`a`; what the three uses of
    /// `log σ` contribute, summed in the order burn's backward registers them).
    pub g_mean: Vec<f32>,
    pub g_value: Vec<f32>,
    pub g_log_std: Vec<f32>,
}

/// The host values of a tensor (detached).
pub fn to_host<const D: usize>(t: &Tensor<D>) -> Vec<f32> {
    t.clone()
        .detach()
        .into_data()
        .try_into_vec::<f32>()
        .expect("f32 tensors")
}

/// The backend's `sum_dim(0)` of an `rows × cols` matrix (the reduction burn's backward performs for a
/// broadcast operand), on host data.
fn sum_rows(v: Vec<f32>, rows: usize, cols: usize) -> Vec<f32> {
    let t = Tensor::<2>::from_data(TensorData::new(v, [rows, cols]), &backend::device());
    t.sum_dim(0)
        .into_data()
        .try_into_vec::<f32>()
        .unwrap_or_default()
}

/// The backend's `mean` of a vector, on host data.
fn backend_mean(v: Vec<f32>) -> f32 {
    let n = v.len();
    let t = Tensor::<1>::from_data(TensorData::new(v, [n]), &backend::device());
    t.mean().into_scalar()
}

/// The backend's `sum` of a vector; at most two entries are summed on the host (`x₀ + x₁` is the only
/// rounding of two, in any order).
fn backend_sum(v: &[f32]) -> f32 {
    match v {
        [] => return 0.0,
        [x] => return *x,
        [x, y] => return x + y,
        _ => {}
    }
    let t = Tensor::<1>::from_data(TensorData::new(v.to_vec(), [v.len()]), &backend::device());
    t.sum().into_scalar()
}

/// The loss and its gradient for one minibatch (see the module doc).
pub fn ppo_loss(x: &LossInput<'_>) -> LossGrad {
    let a = x.log_std.len();
    let m = x.value.len();
    // Forward, step by step as `Ppo::learn` recorded it.
    let inv_std: Vec<f32> = x.log_std.iter().map(|&l| (-l).exp()).collect();
    let diff: Vec<f32> = x
        .actions
        .iter()
        .zip(x.mean)
        .map(|(&u, &mu)| u - mu)
        .collect();
    let z: Vec<f32> = diff
        .iter()
        .enumerate()
        .map(|(k, &d)| d * inv_std[k % a])
        .collect();
    let log_std_sum = backend_sum(x.log_std);
    let half_sq: Vec<f32> = z.iter().map(|&v| (v * v) * -0.5).collect();
    let row_sums = sum_rows_dim1(&half_sq, m, a);
    let log_ratio: Vec<f32> = (0..m)
        .map(|i| ((row_sums[i] - log_std_sum) - a as f32 * 0.5 * LN_2PI) - x.old_logp[i])
        .collect();
    let ratio: Vec<f32> = log_ratio.iter().map(|&l| l.exp()).collect();
    let (lo, hi) = (1.0 - x.clip_coef, 1.0 + x.clip_coef);
    let neg_adv: Vec<f32> = x.adv.iter().map(|&v| -v).collect();
    let pg1: Vec<f32> = (0..m).map(|i| neg_adv[i] * ratio[i]).collect();
    let clipped: Vec<f32> = ratio.iter().map(|&r| clamp(r, lo, hi)).collect();
    let pg2: Vec<f32> = (0..m).map(|i| neg_adv[i] * clipped[i]).collect();
    // `max_pair`: `pg2` where `pg1 < pg2`, else `pg1`.
    let take2: Vec<bool> = (0..m).map(|i| pg1[i] < pg2[i]).collect();
    let pg_max: Vec<f32> = (0..m)
        .map(|i| if take2[i] { pg2[i] } else { pg1[i] })
        .collect();
    let pg_loss = backend_mean(pg_max);
    let dv: Vec<f32> = x
        .value
        .iter()
        .zip(x.returns)
        .map(|(&v, &r)| v - r)
        .collect();
    let v_loss = backend_mean(dv.iter().map(|&d| d * d).collect()) * 0.5;
    let entropy_terms: Vec<f32> = x
        .log_std
        .iter()
        .map(|&l| l + 0.5 * (1.0 + LN_2PI))
        .collect();
    let entropy = backend_sum(&entropy_terms);

    // Backward from `loss = (pg − entropy·c_e) + v·c_v`, seeded with 1 (so the seed's products,
    // `1·c_v` and `−1·c_e`, are exact and left out).
    let mean_scale = (1.0f64 / m as f64) as f32;
    // Value: `mul_scalar(c_v)`, `mul_scalar(0.5)`, `mean`, `square` (`x·x`: two equal
    // contributions), `sub`.
    let g = mean_scale * (x.vf_coef * 0.5);
    let g_value: Vec<f32> = dv
        .iter()
        .map(|&d| {
            let h = g * d;
            h + h
        })
        .collect();
    // Policy: `mean`, `max_pair` (mask), the two products with `−A`, `clamp` (passes where
    // `lo ≤ ρ ≤ hi`), summed into `ρ`; `exp`; the subtractions.
    let g_pg = mean_scale;
    let g_logp: Vec<f32> = (0..m)
        .map(|i| {
            let (g1, g2) = if take2[i] { (0.0, g_pg) } else { (g_pg, 0.0) };
            let c1 = g1 * neg_adv[i];
            let inside = ratio[i] <= hi && ratio[i] >= lo;
            let c2 = if inside { g2 * neg_adv[i] } else { 0.0 };
            let g_ratio = c1 + c2;
            g_ratio * ratio[i]
        })
        .collect();
    // `log π`: the row sum's broadcast, `mul_scalar(−0.5)`, `square` (two equal contributions).
    let g_z: Vec<f32> = z
        .iter()
        .enumerate()
        .map(|(k, &zk)| {
            let g = g_logp[k / a] * -0.5;
            let h = g * zk;
            h + h
        })
        .collect();
    // `z = diff·inv_std` (`inv_std` broadcast over the rows): `diff` gets `g·inv_std`, `inv_std`
    // the row sums of `g·diff`.
    let g_mean: Vec<f32> = g_z
        .iter()
        .enumerate()
        .map(|(k, &g)| -(g * inv_std[k % a]))
        .collect();
    // One reduction for both sums over the rows: `g·diff` (`a` columns) and `−g_logp`.
    let mut cols = Vec::with_capacity(m * (a + 1));
    for (i, row) in g_z.chunks(a).enumerate() {
        cols.extend(row.iter().zip(&diff[i * a..]).map(|(&g, &d)| g * d));
        cols.push(-g_logp[i]);
    }
    let sums = sum_rows(cols, m, a + 1);
    let (g_inv, s_logp) = (&sums[..a], sums[a]);
    // `log σ` is read three times: `−Σ log σ` in `log π` (the broadcast's sum of `−g`), the entropy
    // (`−c_e` each) and `exp(−log σ)`.
    let g_ent = -x.ent_coef;
    let g_log_std: Vec<f32> = (0..a)
        .map(|d| {
            let via_exp = -(g_inv[d] * inv_std[d]);
            (g_ent + s_logp) + via_exp
        })
        .collect();
    LossGrad {
        pg_loss,
        v_loss,
        entropy,
        log_ratio,
        g_mean,
        g_value,
        g_log_std,
    }
}

/// The scalar whose backward gives the networks the loss's gradient: `Σ mean·g_mean + Σ value·g_value`,
/// plus `Σ log_std·g_log_std` unless the log-std is fixed (its gradient at each output is `1·g`,
/// exactly `g`). `mean` is `m × a`, `value` `m × 1`, on `device`.
pub fn surrogate(
    mean: Tensor<2>,
    value: Tensor<2>,
    log_std: Option<Tensor<1>>,
    g: &LossGrad,
    device: &burn::tensor::Device,
) -> Tensor<1> {
    let (m, a) = (g.g_value.len(), g.g_log_std.len());
    let t2 =
        |v: &[f32], w: usize| Tensor::<2>::from_data(TensorData::new(v.to_vec(), [m, w]), device);
    let loss = (mean * t2(&g.g_mean, a)).sum() + (value * t2(&g.g_value, 1)).sum();
    match log_std {
        Some(s) => {
            let gs = Tensor::<1>::from_data(TensorData::new(g.g_log_std.clone(), [a]), device);
            loss + (s * gs).sum()
        }
        None => loss,
    }
}

/// Row sums of an `m × a` matrix as the backend's `sum_dim(1)` (on the host for `a ≤ 2`, as
/// [`backend_sum`]).
fn sum_rows_dim1(v: &[f32], m: usize, a: usize) -> Vec<f32> {
    if a <= 2 {
        return v.chunks(a.max(1)).map(backend_sum).collect();
    }
    let t = Tensor::<2>::from_data(TensorData::new(v.to_vec(), [m, a]), &backend::device());
    t.sum_dim(1)
        .into_data()
        .try_into_vec::<f32>()
        .unwrap_or_default()
}

/// burn's `clamp(min, max)`: `clamp_max` then `clamp_min`.
fn clamp(x: f32, lo: f32, hi: f32) -> f32 {
    let y = if x > hi { hi } else { x };
    if y < lo {
        lo
    } else {
        y
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Tensor;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The loss as `Ppo::learn` recorded it in burn's autodiff graph before this module, on the
    /// networks' outputs `mean` (`m × a`), `value` (`m × 1`) and `log_std`, with `x`'s rollout data:
    /// `(loss, pg_loss, v_loss, entropy, log_ratio)`.
    fn recorded(
        mean: Tensor<2>,
        value: Tensor<2>,
        log_std: Tensor<1>,
        x: &LossInput<'_>,
    ) -> [Tensor<1>; 5] {
        let device = backend::autodiff_device();
        let (m, a) = (x.value.len(), x.log_std.len());
        let t1 =
            |v: &[f32]| Tensor::<1>::from_data(TensorData::new(v.to_vec(), [v.len()]), &device);
        let actions = Tensor::<2>::from_data(TensorData::new(x.actions.to_vec(), [m, a]), &device);
        let inv_std = log_std.clone().neg().exp().unsqueeze::<2>();
        let z = (actions - mean).mul(inv_std);
        let logp = z.square().mul_scalar(-0.5).sum_dim(1).reshape([m])
            - log_std.clone().sum()
            - a as f32 * 0.5 * LN_2PI;
        let log_ratio = logp - t1(x.old_logp);
        let ratio = log_ratio.clone().exp();
        let pg1 = t1(x.adv).neg().mul(ratio.clone());
        let pg2 = t1(x.adv)
            .neg()
            .mul(ratio.clamp(1.0 - x.clip_coef, 1.0 + x.clip_coef));
        let pg_loss = pg1.max_pair(pg2).mean();
        let v_loss = (value.reshape([m]) - t1(x.returns))
            .square()
            .mean()
            .mul_scalar(0.5);
        let entropy = log_std.add_scalar(0.5 * (1.0 + LN_2PI)).sum();
        let loss = pg_loss.clone() - entropy.clone().mul_scalar(x.ent_coef)
            + v_loss.clone().mul_scalar(x.vf_coef);
        [loss, pg_loss, v_loss, entropy, log_ratio]
    }

    /// [`recorded`] with the outputs as leaves: burn's loss values and gradients.
    fn burn_loss(x: &LossInput<'_>) -> LossGrad {
        let device = backend::autodiff_device();
        let (m, a) = (x.value.len(), x.log_std.len());
        let t2 = |v: &[f32], w: usize| {
            Tensor::<2>::from_data(TensorData::new(v.to_vec(), [m, w]), &device).require_grad()
        };
        let (mean, value) = (t2(x.mean, a), t2(x.value, 1));
        let log_std = Tensor::<1>::from_data(TensorData::new(x.log_std.to_vec(), [a]), &device)
            .require_grad();
        let [loss, pg_loss, v_loss, entropy, log_ratio] =
            recorded(mean.clone(), value.clone(), log_std.clone(), x);
        let grads = loss.backward();
        LossGrad {
            pg_loss: pg_loss.into_scalar(),
            v_loss: v_loss.into_scalar(),
            entropy: entropy.into_scalar(),
            log_ratio: to_host(&log_ratio),
            g_mean: to_host(&mean.grad(&grads).unwrap()),
            g_value: to_host(&value.grad(&grads).unwrap()),
            g_log_std: to_host(&log_std.grad(&grads).unwrap()),
        }
    }

    /// The networks' gradient through the surrogate of `Ppo::learn` equals the one through the loss
    /// recorded in the graph, bit for bit, with a learned and a fixed log-std.
    #[test]
    fn surrogate_gives_the_networks_burns_gradient() {
        use crate::ppo::ActorCritic;
        let device = backend::autodiff_device();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for (round, fixed) in [(0, false), (1, true), (2, false)] {
            let (m, o, a) = (64, 4, 2);
            let model = ActorCritic::new(o, a, &[16, 16], -0.5, &mut rng, &device);
            let mut v = |n: usize, s: f32| -> Vec<f32> {
                (0..n).map(|_| rng.random_range(-s..s)).collect()
            };
            let (obs, actions, old_logp, adv, returns) = (
                v(m * o, 2.0),
                v(m * a, 1.0),
                v(m, 2.0),
                v(m, 2.0),
                v(m, 3.0),
            );
            let obs = || Tensor::<2>::from_data(TensorData::new(obs.clone(), [m, o]), &device);
            let (mean, value) = (model.mean(obs()), model.value(obs()));
            let log_std = model.log_std();
            let (mean_h, value_h, log_std_h) = (to_host(&mean), to_host(&value), to_host(&log_std));
            let x = LossInput {
                mean: &mean_h,
                value: &value_h,
                log_std: &log_std_h,
                actions: &actions,
                old_logp: &old_logp,
                adv: &adv,
                returns: &returns,
                clip_coef: 0.2,
                ent_coef: 0.01,
                vf_coef: 0.5,
            };
            // Recorded in the graph (the update before this module; a forward of its own, since a
            // graph is consumed by its backward).
            let ls = if fixed {
                model.log_std().detach()
            } else {
                model.log_std()
            };
            let [loss, ..] = recorded(model.mean(obs()), model.value(obs()), ls, &x);
            let mut grads = loss.backward();
            let in_graph = to_host(&model.flat_grads(&mut grads));
            // Through the surrogate, as `Ppo::learn` does now.
            let loss = surrogate(
                mean,
                value,
                (!fixed).then_some(log_std),
                &ppo_loss(&x),
                &device,
            );
            let mut grads = loss.backward();
            let through = to_host(&model.flat_grads(&mut grads));
            assert!(
                same(&in_graph, &through),
                "round {round} (fixed log-std: {fixed})"
            );
            assert!(in_graph.iter().any(|&g| g != 0.0));
        }
    }

    /// Equal, with `−0 = +0` (a zero's sign reaches no parameter).
    fn same(a: &[f32], b: &[f32]) -> bool {
        a.len() == b.len()
            && a.iter()
                .zip(b)
                .all(|(x, y)| x == y || (x.is_nan() && y.is_nan()))
    }

    #[test]
    fn host_gradient_is_burns_bit_for_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for round in 0..300 {
            let (m, a) = ([64, 64, 32, 7, 1][round % 5], [2, 1, 3][round % 3]);
            let mut v = |n: usize, s: f32| -> Vec<f32> {
                (0..n).map(|_| rng.random_range(-s..s)).collect()
            };
            let mean = v(m * a, 1.0);
            let value = v(m, 5.0);
            let log_std = v(a, 1.5);
            let mut actions = v(m * a, 1.2);
            let old_logp = v(m, 3.0);
            let mut adv = v(m, 2.0);
            let returns = v(m, 5.0);
            // Exact zeros too: an action at its mean (z = 0), a zero advantage.
            if round % 4 == 0 {
                actions[0] = mean[0];
                adv[m - 1] = 0.0;
            }
            let x = LossInput {
                mean: &mean,
                value: &value,
                log_std: &log_std,
                actions: &actions,
                old_logp: &old_logp,
                adv: &adv,
                returns: &returns,
                clip_coef: [0.2, 0.1, 0.3][round % 3],
                ent_coef: [0.0, 0.01][round % 2],
                vf_coef: [0.5, 1.0][round % 2],
            };
            let (host, burn) = (ppo_loss(&x), burn_loss(&x));
            assert_eq!(
                host.pg_loss.to_bits(),
                burn.pg_loss.to_bits(),
                "round {round}: pg"
            );
            assert_eq!(
                host.v_loss.to_bits(),
                burn.v_loss.to_bits(),
                "round {round}: v"
            );
            assert_eq!(
                host.entropy.to_bits(),
                burn.entropy.to_bits(),
                "round {round}: ent"
            );
            assert!(
                same(&host.log_ratio, &burn.log_ratio),
                "round {round}: log ratio"
            );
            assert!(same(&host.g_value, &burn.g_value), "round {round}: g_value");
            assert!(same(&host.g_mean, &burn.g_mean), "round {round}: g_mean");
            assert!(
                same(&host.g_log_std, &burn.g_log_std),
                "round {round}: g_log_std {:?} vs {:?}",
                host.g_log_std,
                burn.g_log_std
            );
        }
    }
}
