//! The actor-critic networks: a Gaussian policy (tanh mean, state-independent log-std) and a value
//! network, both MLPs with LeakyReLU hidden activations (as in the paper's appendix).
//!
//! Parameters are initialised from the trainer's own seeded RNG (orthogonal, as CleanRL does:
//! gain √2 for hidden layers, 0.01 for the policy's output, 1 for the value's), never from the
//! backend's global RNG, so that runs in parallel threads stay deterministic.

use burn::module::{Module, Param, ParamId};
use burn::nn::Linear;
use burn::tensor::activation::{leaky_relu, tanh};
use burn::tensor::{Device, Gradients, Tensor, TensorData};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

/// Negative slope of the hidden LeakyReLU activations (PyTorch's default).
pub const LEAKY_SLOPE: f64 = 0.01;

/// Policy mean network, value network and the policy's log standard deviation.
#[derive(Module, Debug)]
pub struct ActorCritic {
    actor: Vec<Linear>,
    critic: Vec<Linear>,
    log_std: Param<Tensor<1>>,
}

/// A `rows × cols` matrix with orthonormal rows or columns (whichever are fewer), times `gain`.
fn orthogonal(rows: usize, cols: usize, gain: f32, rng: &mut dyn Rng) -> Vec<f32> {
    // Gram-Schmidt on the columns of a tall Gaussian matrix (long × short), then transpose if needed.
    let (long, short) = (rows.max(cols), rows.min(cols));
    let mut q: Vec<Vec<f64>> = (0..short)
        .map(|_| {
            (0..long)
                .map(|_| StandardNormal.sample(rng))
                .collect::<Vec<f64>>()
        })
        .collect();
    for j in 0..short {
        for k in 0..j {
            let dot: f64 = q[j].iter().zip(&q[k]).map(|(a, b)| a * b).sum();
            let qk = q[k].clone();
            q[j].iter_mut().zip(&qk).for_each(|(a, b)| *a -= dot * b);
        }
        let norm = q[j].iter().map(|a| a * a).sum::<f64>().sqrt().max(1e-12);
        q[j].iter_mut().for_each(|a| *a /= norm);
    }
    let mut out = vec![0.0f32; rows * cols];
    for r in 0..rows {
        for c in 0..cols {
            // Column j of the tall matrix is q[j]; entry (i, j) is q[j][i].
            let v = if rows >= cols { q[c][r] } else { q[r][c] };
            out[r * cols + c] = (v * gain as f64) as f32;
        }
    }
    out
}

fn linear(d_in: usize, d_out: usize, gain: f32, rng: &mut dyn Rng, device: &Device) -> Linear {
    // burn stores the weight as [d_input, d_output].
    let w = orthogonal(d_in, d_out, gain, rng);
    Linear {
        weight: Param::from_data(TensorData::new(w, [d_in, d_out]), device),
        bias: Some(Param::from_data(
            TensorData::new(vec![0.0f32; d_out], [d_out]),
            device,
        )),
    }
}

fn mlp(layers: &[Linear], input: Tensor<2>) -> Tensor<2> {
    let last = layers.len() - 1;
    layers.iter().enumerate().fold(input, |x, (i, layer)| {
        let y = layer.forward(x);
        if i < last {
            leaky_relu(y, LEAKY_SLOPE)
        } else {
            y
        }
    })
}

fn sizes(input: usize, hidden: &[usize], output: usize) -> Vec<(usize, usize)> {
    let dims: Vec<usize> = std::iter::once(input)
        .chain(hidden.iter().copied())
        .chain([output])
        .collect();
    dims.windows(2).map(|w| (w[0], w[1])).collect()
}

impl ActorCritic {
    /// New networks `obs_dim → hidden… → act_dim` (policy) and `obs_dim → hidden… → 1` (value).
    pub fn new(
        obs_dim: usize,
        act_dim: usize,
        hidden: &[usize],
        init_log_std: f32,
        rng: &mut dyn Rng,
        device: &Device,
    ) -> Self {
        let build = |out: usize, out_gain: f32, rng: &mut dyn Rng| -> Vec<Linear> {
            let layers = sizes(obs_dim, hidden, out);
            let last = layers.len() - 1;
            layers
                .into_iter()
                .enumerate()
                .map(|(i, (a, b))| {
                    linear(
                        a,
                        b,
                        if i < last { 2f32.sqrt() } else { out_gain },
                        rng,
                        device,
                    )
                })
                .collect()
        };
        let actor = build(act_dim, 0.01, rng);
        let critic = build(1, 1.0, rng);
        let log_std = Param::from_data(
            TensorData::new(vec![init_log_std; act_dim], [act_dim]),
            device,
        );
        ActorCritic {
            actor,
            critic,
            log_std,
        }
    }

    /// The policy mean, `tanh(actor(obs))`: `[batch, act_dim]` in `[-1, 1]`.
    pub fn mean(&self, obs: Tensor<2>) -> Tensor<2> {
        tanh(mlp(&self.actor, obs))
    }

    /// The value estimate: `[batch, 1]`.
    pub fn value(&self, obs: Tensor<2>) -> Tensor<2> {
        mlp(&self.critic, obs)
    }

    /// The policy's log standard deviation: `[act_dim]`.
    pub fn log_std(&self) -> Tensor<1> {
        self.log_std.val()
    }

    fn linears(&self) -> impl Iterator<Item = &Linear> {
        self.actor.iter().chain(&self.critic)
    }

    /// The parameter tensors in a fixed order (weight, bias per layer, the policy's layers first,
    /// then the value's; `log_std` last), with their shapes.
    fn params(&self) -> Vec<(ParamId, Tensor<1>, Vec<usize>)> {
        let mut out = Vec::new();
        for l in self.linears() {
            let b = l.bias.as_ref().expect("layers have biases");
            out.push((
                l.weight.id,
                l.weight.val().flatten(0, 1),
                l.weight.shape().to_vec(),
            ));
            out.push((b.id, b.val(), b.shape().to_vec()));
        }
        out.push((
            self.log_std.id,
            self.log_std.val(),
            self.log_std.shape().to_vec(),
        ));
        out
    }

    /// The lengths of the parameter tensors in the flat layout of [`flat_params`](Self::flat_params).
    pub fn param_sizes(&self) -> Vec<usize> {
        self.params()
            .into_iter()
            .map(|(_, _, shape)| shape.iter().product())
            .collect()
    }

    /// Every parameter, flattened and concatenated in [`params`](Self::params)' order, without
    /// autodiff: the vector the optimiser updates in one piece.
    pub fn flat_params(&self) -> Tensor<1> {
        Tensor::cat(
            self.params()
                .into_iter()
                .map(|(_, t, _)| t.inner())
                .collect(),
            0,
        )
    }

    /// The gradients of one backward pass in the layout of [`flat_params`](Self::flat_params)
    /// (zeros for a parameter the loss does not reach), without autodiff.
    pub fn flat_grads(&self, grads: &mut Gradients) -> Tensor<1> {
        let device = self.log_std.val().device().inner();
        let or_zeros =
            |g: Option<Tensor<1>>, n: usize| g.unwrap_or_else(|| Tensor::zeros([n], &device));
        let mut parts = Vec::new();
        for l in self.linears() {
            let w = l.weight.val();
            let n = w.shape().num_elements();
            parts.push(or_zeros(w.grad_remove(grads).map(|g| g.reshape([n])), n));
            let b = l.bias.as_ref().expect("layers have biases").val();
            let n = b.shape().num_elements();
            parts.push(or_zeros(b.grad_remove(grads), n));
        }
        let s = self.log_std.val();
        let n = s.shape().num_elements();
        parts.push(or_zeros(s.grad_remove(grads), n));
        Tensor::cat(parts, 0)
    }

    /// These networks with every parameter replaced by its slice of `flat` (the layout of
    /// [`flat_params`](Self::flat_params)), ids kept, on the autodiff `device`.
    pub fn with_flat_params(self, flat: Tensor<1>) -> Self {
        // Each parameter becomes a leaf of the autodiff graph again (reshaped before, not after).
        let mut offset = 0;
        let mut next = |n: usize| -> Tensor<1> {
            let t = flat.clone().slice(offset..offset + n);
            offset += n;
            t
        };
        let ActorCritic {
            actor,
            critic,
            log_std,
        } = self;
        let mut layers = |ls: Vec<Linear>| -> Vec<Linear> {
            ls.into_iter()
                .map(|l| {
                    let [d_in, d_out] = l.weight.shape().dims::<2>();
                    let w = next(d_in * d_out).reshape([d_in, d_out]);
                    let b = l.bias.expect("layers have biases");
                    let bias = next(d_out);
                    Linear {
                        weight: Param::initialized(l.weight.id, leaf(w)),
                        bias: Some(Param::initialized(b.id, leaf(bias))),
                    }
                })
                .collect()
        };
        let actor = layers(actor);
        let critic = layers(critic);
        let n = log_std.shape().dims::<1>()[0];
        let log_std = Param::initialized(log_std.id, leaf(next(n)));
        ActorCritic {
            actor,
            critic,
            log_std,
        }
    }
}

/// An inner tensor as a parameter of the autodiff graph.
fn leaf<const D: usize>(t: Tensor<D>) -> Tensor<D> {
    Tensor::from_inner(t).require_grad()
}

/// Scales a flat gradient ([`ActorCritic::flat_grads`]) so that its global L2 norm is at most
/// `max_norm` (PyTorch's `clip_grad_norm_`; burn's own `GradientClipping::Norm` clips each tensor
/// separately). `sizes` are the parameter tensors' lengths ([`ActorCritic::param_sizes`]).
/// Returns the clipped gradient and the norm before clipping.
///
/// The squared norm is summed per parameter tensor, weights first, then `log_std`, then the biases,
/// and those partial sums are added: the order of the per-tensor clipping this replaces, so that the
/// result is bit-identical to it.
pub fn clip_grad_norm(flat: Tensor<1>, sizes: &[usize], max_norm: f32) -> (Tensor<1>, f32) {
    let mut starts = Vec::with_capacity(sizes.len());
    let mut offset = 0;
    for &n in sizes {
        starts.push(offset..offset + n);
        offset += n;
    }
    let k = sizes.len();
    // Layout: [w, b] per layer, then log_std; order of the partial sums: weights, log_std, biases.
    let order = (0..k - 1)
        .step_by(2)
        .chain([k - 1])
        .chain((1..k - 1).step_by(2));
    let squared = flat.clone().square();
    let partial: Vec<Tensor<1>> = order
        .map(|i| squared.clone().slice(starts[i].clone()).sum())
        .collect();
    let norm = Tensor::cat(partial, 0).sum().into_scalar::<f32>().sqrt();
    if norm > max_norm && norm.is_finite() {
        (flat.mul_scalar(max_norm / (norm + 1e-6)), norm)
    } else {
        (flat, norm)
    }
}

#[cfg(test)]
mod tests {
    use super::orthogonal;
    use rand::SeedableRng;

    #[test]
    fn orthogonal_has_orthonormal_columns_or_rows() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        for (r, c) in [(5, 3), (3, 5), (4, 4)] {
            let m = orthogonal(r, c, 1.0, &mut rng);
            let (short, by_col) = if r >= c { (c, true) } else { (r, false) };
            for i in 0..short {
                for j in 0..short {
                    let dot: f32 = if by_col {
                        (0..r).map(|k| m[k * c + i] * m[k * c + j]).sum()
                    } else {
                        (0..c).map(|k| m[i * c + k] * m[j * c + k]).sum()
                    };
                    let want = if i == j { 1.0 } else { 0.0 };
                    assert!((dot - want).abs() < 1e-5, "{r}x{c} ({i},{j}) = {dot}");
                }
            }
        }
    }
}
