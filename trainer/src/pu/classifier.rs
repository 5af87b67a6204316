//! ζθ(s): the labeled-vs-unlabeled classifier (MLP, LeakyReLU hidden layers, sigmoid output), trained
//! with binary cross-entropy — demonstration states positive, unlabeled states negative.
//!
//! Two views of the same network:
//! - [`Classifier`] owns the burn module and its Adam optimiser and does the training;
//! - [`FloatMlp`] is a plain-Rust copy of the weights for fast per-state evaluation (the policy's cost,
//!   the IoU grid, the memory ranking) and for export.

use burn::module::{Module, Param, ParamId};
use burn::nn::Linear;
use burn::optim::decay::WeightDecayConfig;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{activation, Bytes, Device, Tensor, TensorData};
use rand::seq::SliceRandom;
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

/// Hyperparameters of ζθ and of its training.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClassifierConfig {
    /// Hidden layer widths (the paper: `[4]` for Point-Circle, `[16, 16]` for Point-Obstacle).
    pub hidden: Vec<usize>,
    /// Adam learning rate (the paper: 0.03 for the point environments).
    pub lr: f64,
    /// Passes over the training set per constraint update.
    pub epochs: usize,
    /// Positives and negatives per minibatch (each; the loss balances the two classes).
    pub batch_size: usize,
    /// Negative slope of the LeakyReLU hidden activations.
    #[serde(default = "default_slope")]
    pub leaky_slope: f32,
    /// Label smoothing ε: positives are trained towards `1 − ε`, negatives towards `ε`, so the logit
    /// stays near `±ln((1 − ε)/ε)` instead of growing without bound (ζ does not saturate). 0: plain BCE.
    #[serde(default, skip_serializing_if = "crate::skip::is_zero")]
    pub label_smoothing: f32,
    /// L2 weight decay of Adam (0: none).
    #[serde(default, skip_serializing_if = "crate::skip::is_zero")]
    pub weight_decay: f64,
}

fn default_slope() -> f32 {
    0.01
}

/// The burn module of ζθ: a stack of linear layers; the output is the logit (ζ = sigmoid(logit)).
#[derive(Module, Debug)]
pub struct ZetaNet {
    layers: Vec<Linear>,
    #[module(skip)]
    slope: f64,
}

impl ZetaNet {
    /// Logits of a batch. Shapes: `x: [batch, inputs]` → `[batch, 1]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let last = self.layers.len() - 1;
        let mut h = x;
        for (i, layer) in self.layers.iter().enumerate() {
            h = layer.forward(h);
            if i < last {
                h = activation::leaky_relu(h, self.slope);
            }
        }
        h
    }
}

/// Per-input affine normalisation `(s[k] − mean) / std` applied before the first layer. (The
/// exported file stores the reciprocal: `pucl-core`'s `FloatModelSpec::scale` multiplies.)
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Normalisation {
    /// Subtracted from each input.
    pub mean: Vec<f32>,
    /// Each centred input is divided by this standard deviation (always > 0). Checkpoints written
    /// before the rename call it `scale`.
    #[serde(alias = "scale")]
    pub std: Vec<f32>,
}

impl Normalisation {
    /// Mean and standard deviation of the selected entries of `states` (std floored at 1e-3).
    pub fn fit(states: &[Vec<f32>], inputs: &[usize]) -> Self {
        let n = states.len().max(1) as f64;
        let mut mean = vec![0.0f64; inputs.len()];
        let mut sq = vec![0.0f64; inputs.len()];
        for s in states {
            for (k, &i) in inputs.iter().enumerate() {
                mean[k] += s[i] as f64 / n;
            }
        }
        for s in states {
            for (k, &i) in inputs.iter().enumerate() {
                sq[k] += (s[i] as f64 - mean[k]).powi(2) / n;
            }
        }
        Normalisation {
            mean: mean.iter().map(|&m| m as f32).collect(),
            std: sq.iter().map(|&v| (v.sqrt() as f32).max(1e-3)).collect(),
        }
    }
}

/// A dense layer of the plain-Rust copy: `y = x·W + b`, `W` stored `[inputs][outputs]` row-major
/// (burn's layout).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DenseLayer {
    /// Input width.
    pub inputs: usize,
    /// Output width.
    pub outputs: usize,
    /// Weights, `inputs × outputs`, row-major.
    pub weights: Vec<f32>,
    /// Biases, `outputs`.
    pub bias: Vec<f32>,
}

/// The float classifier as plain data: input selection, normalisation, layers, LeakyReLU slope.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FloatMlp {
    /// Which entries of the environment state the network reads.
    pub inputs: Vec<usize>,
    /// Input normalisation.
    pub norm: Normalisation,
    /// Layers; all but the last are followed by LeakyReLU.
    pub layers: Vec<DenseLayer>,
    /// LeakyReLU negative slope.
    pub slope: f32,
}

impl FloatMlp {
    /// The logit of ζθ at a full environment state.
    pub fn logit(&self, state: &[f32]) -> f32 {
        let mut h: Vec<f32> = self
            .inputs
            .iter()
            .enumerate()
            .map(|(k, &i)| (state[i] - self.norm.mean[k]) / self.norm.std[k])
            .collect();
        let last = self.layers.len() - 1;
        for (l, layer) in self.layers.iter().enumerate() {
            let mut out = layer.bias.clone();
            for (i, &x) in h.iter().enumerate() {
                let row = &layer.weights[i * layer.outputs..(i + 1) * layer.outputs];
                for (o, &w) in out.iter_mut().zip(row) {
                    *o += x * w;
                }
            }
            if l < last {
                for o in &mut out {
                    if *o < 0.0 {
                        *o *= self.slope;
                    }
                }
            }
            h = out;
        }
        h[0]
    }

    /// ζθ(s) = sigmoid(logit).
    pub fn zeta(&self, state: &[f32]) -> f32 {
        sigmoid(self.logit(state))
    }

    /// ζθ over many states.
    pub fn zetas(&self, states: &[Vec<f32>]) -> Vec<f32> {
        states.iter().map(|s| self.zeta(s)).collect()
    }
}

/// The logistic function.
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// Losses of one constraint update (means over the last epoch).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainStats {
    /// Mean BCE over the positive (demonstration) states.
    pub positive_loss: f32,
    /// Mean BCE over the negative (unlabeled and memory) states.
    pub negative_loss: f32,
    /// Gradient steps taken.
    pub steps: usize,
}

/// ζθ with its optimiser: the trainable side.
pub struct Classifier {
    config: ClassifierConfig,
    inputs: Vec<usize>,
    norm: Normalisation,
    net: ZetaNet,
    optim: ModuleOptimizer,
    device: Device,
}

/// Parameter ids are fixed (not drawn from a global counter) so that a saved optimiser state matches
/// the parameters of a network rebuilt in another process.
const PARAM_ID_BASE: u64 = 0x5a45_5441_0000;

impl Classifier {
    /// A freshly initialised ζθ reading `inputs` of the state, normalised with `norm`.
    /// Weights are drawn from `rng` (PyTorch's default `U(±1/√fan_in)`), never from a global RNG.
    pub fn new(
        config: ClassifierConfig,
        inputs: Vec<usize>,
        norm: Normalisation,
        device: &Device,
        rng: &mut impl Rng,
    ) -> Self {
        let mut widths = vec![inputs.len()];
        widths.extend(&config.hidden);
        widths.push(1);
        let layers = widths
            .windows(2)
            .enumerate()
            .map(|(l, w)| {
                let (fan_in, fan_out) = (w[0], w[1]);
                let k = 1.0 / (fan_in as f32).sqrt();
                let weights: Vec<f32> = (0..fan_in * fan_out)
                    .map(|_| rng.random_range(-k..k))
                    .collect();
                let bias: Vec<f32> = (0..fan_out).map(|_| rng.random_range(-k..k)).collect();
                linear_from(l, fan_in, fan_out, weights, bias, device)
            })
            .collect();
        let net = ZetaNet {
            layers,
            slope: config.leaky_slope as f64,
        };
        Self::assemble(config, inputs, norm, net, device)
    }

    /// A freshly initialised classifier of the same shape, inputs and normalisation (weights from
    /// `rng`, a fresh optimiser).
    pub fn reinitialised(&self, rng: &mut impl Rng) -> Self {
        Classifier::new(
            self.config.clone(),
            self.inputs.clone(),
            self.norm.clone(),
            &self.device,
            rng,
        )
    }

    /// Rebuilds a classifier from a plain-Rust copy of its weights (the optimiser starts fresh unless
    /// [`Classifier::load_optimiser`] follows).
    pub fn from_float(config: ClassifierConfig, mlp: &FloatMlp, device: &Device) -> Self {
        let layers = mlp
            .layers
            .iter()
            .enumerate()
            .map(|(l, d)| {
                linear_from(
                    l,
                    d.inputs,
                    d.outputs,
                    d.weights.clone(),
                    d.bias.clone(),
                    device,
                )
            })
            .collect();
        let net = ZetaNet {
            layers,
            slope: mlp.slope as f64,
        };
        Self::assemble(config, mlp.inputs.clone(), mlp.norm.clone(), net, device)
    }

    fn assemble(
        config: ClassifierConfig,
        inputs: Vec<usize>,
        norm: Normalisation,
        net: ZetaNet,
        device: &Device,
    ) -> Self {
        let optim = adam(&config);
        Classifier {
            config,
            inputs,
            norm,
            net,
            optim,
            device: device.clone(),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &ClassifierConfig {
        &self.config
    }

    /// One constraint update: `epochs` passes of balanced-BCE minibatch Adam steps, positives labelled
    /// 1 and negatives 0. With no negatives there is nothing to contrast and the network is unchanged.
    pub fn train(
        &mut self,
        positives: &[Vec<f32>],
        negatives: &[Vec<f32>],
        rng: &mut impl Rng,
    ) -> TrainStats {
        self.train_epochs(positives, negatives, self.config.epochs, rng)
    }

    /// [`Classifier::train`] with `epochs` passes instead of the configured number.
    pub fn train_epochs(
        &mut self,
        positives: &[Vec<f32>],
        negatives: &[Vec<f32>],
        epochs: usize,
        rng: &mut impl Rng,
    ) -> TrainStats {
        let mut stats = TrainStats::default();
        if positives.is_empty() || negatives.is_empty() {
            return stats;
        }
        let pos = self.features(positives);
        let neg = self.features(negatives);
        let width = self.inputs.len();
        let b = self.config.batch_size.max(1);
        let (np, nn) = (positives.len(), negatives.len());
        let steps_per_epoch = np.max(nn).div_ceil(b);
        let eps = self.config.label_smoothing as f64;
        let mut pos_order: Vec<usize> = (0..np).collect();
        let mut neg_order: Vec<usize> = (0..nn).collect();
        for _ in 0..epochs {
            pos_order.shuffle(rng);
            neg_order.shuffle(rng);
            let (mut sum_p, mut sum_n) = (0.0f32, 0.0f32);
            for step in 0..steps_per_epoch {
                // Cycle through the smaller set so that every minibatch holds b of each class.
                let take = |order: &[usize], data: &[f32]| -> Vec<f32> {
                    (0..b.min(order.len()))
                        .flat_map(|j| {
                            let i = order[(step * b + j) % order.len()];
                            data[i * width..(i + 1) * width].iter().copied()
                        })
                        .collect()
                };
                let xp = take(&pos_order, &pos);
                let xn = take(&neg_order, &neg);
                let (bp, bn) = (xp.len() / width, xn.len() / width);
                let xp = Tensor::<2>::from_data(TensorData::new(xp, [bp, width]), &self.device);
                let xn = Tensor::<2>::from_data(TensorData::new(xn, [bn, width]), &self.device);
                // BCE with logits: −log σ(z) for positives, −log(1 − σ(z)) = −log σ(−z) for negatives;
                // with label smoothing ε the targets are 1 − ε and ε.
                let (zp, zn) = (self.net.forward(xp), self.net.forward(xn));
                let loss_p = smoothed_bce(zp, 1.0 - eps);
                let loss_n = smoothed_bce(zn, eps);
                let loss = loss_p.clone() + loss_n.clone();
                sum_p += loss_p.into_scalar::<f32>();
                sum_n += loss_n.into_scalar::<f32>();
                let grads = GradientsParams::from_grads(loss.backward(), &self.net);
                let net = std::mem::replace(&mut self.net, placeholder(&self.device));
                self.net = self.optim.step(self.config.lr, net, grads);
                stats.steps += 1;
            }
            stats.positive_loss = sum_p / steps_per_epoch as f32;
            stats.negative_loss = sum_n / steps_per_epoch as f32;
        }
        stats
    }

    /// One Adam step on a loss built from the network (for learners with their own loss, such as
    /// MECL); returns the loss value.
    pub(crate) fn gradient_step(
        &mut self,
        loss: impl FnOnce(&ZetaNet, &Device) -> Tensor<1>,
    ) -> f32 {
        let loss = loss(&self.net, &self.device);
        let value = loss.clone().into_scalar::<f32>();
        let grads = GradientsParams::from_grads(loss.backward(), &self.net);
        let net = std::mem::replace(&mut self.net, placeholder(&self.device));
        self.net = self.optim.step(self.config.lr, net, grads);
        value
    }

    /// Width of the network's input (the selected state entries).
    pub fn input_width(&self) -> usize {
        self.inputs.len()
    }

    /// The selected, normalised inputs of many states, flattened row-major.
    pub(crate) fn features(&self, states: &[Vec<f32>]) -> Vec<f32> {
        states
            .iter()
            .flat_map(|s| {
                self.inputs
                    .iter()
                    .enumerate()
                    .map(|(k, &i)| (s[i] - self.norm.mean[k]) / self.norm.std[k])
            })
            .collect()
    }

    /// A plain-Rust copy of the current network.
    pub fn to_float(&self) -> FloatMlp {
        let layers = self
            .net
            .layers
            .iter()
            .map(|lin| {
                let [inputs, outputs] = lin.weight.val().dims();
                let weights = lin
                    .weight
                    .val()
                    .into_data()
                    .try_to_vec::<f32>()
                    .expect("f32 weights");
                let bias = match &lin.bias {
                    Some(b) => b.val().into_data().try_to_vec::<f32>().expect("f32 bias"),
                    None => vec![0.0; outputs],
                };
                DenseLayer {
                    inputs,
                    outputs,
                    weights,
                    bias,
                }
            })
            .collect();
        FloatMlp {
            inputs: self.inputs.clone(),
            norm: self.norm.clone(),
            layers,
            slope: self.net.slope as f32,
        }
    }

    /// The Adam state as bytes (burn's optimiser record), for checkpoints.
    pub fn optimiser_bytes(&self) -> Result<Vec<u8>, String> {
        self.optim
            .into_bytes()
            .map(|b| b.to_vec())
            .map_err(|e| format!("cannot serialise the classifier optimiser: {e:?}"))
    }

    /// Restores the Adam state saved by [`Classifier::optimiser_bytes`].
    pub fn load_optimiser_bytes(&mut self, bytes: Vec<u8>) -> Result<(), String> {
        let optim = std::mem::replace(&mut self.optim, adam(&self.config));
        self.optim = optim
            .from_bytes(Bytes::from_bytes_vec(bytes))
            .map_err(|e| format!("cannot restore the classifier optimiser: {e:?}"))?;
        Ok(())
    }
}

/// Adam, with the configured weight decay.
fn adam(config: &ClassifierConfig) -> ModuleOptimizer {
    let wd =
        (config.weight_decay > 0.0).then(|| WeightDecayConfig::new(config.weight_decay as f32));
    AdamConfig::new().with_weight_decay(wd).init()
}

/// Mean binary cross-entropy of logits `z: [batch, 1]` against the target probability `y`:
/// `−y·log σ(z) − (1 − y)·log σ(−z)` (exact in logits, no `log(0)`).
fn smoothed_bce(z: Tensor<2>, y: f64) -> Tensor<1> {
    let pos = |z: Tensor<2>| activation::log_sigmoid(z).mean().neg();
    let neg = |z: Tensor<2>| activation::log_sigmoid(z.neg()).mean().neg();
    if y >= 1.0 {
        pos(z)
    } else if y <= 0.0 {
        neg(z)
    } else {
        pos(z.clone()).mul_scalar(y) + neg(z).mul_scalar(1.0 - y)
    }
}

/// A linear layer with given weights (`[fan_in][fan_out]` row-major) and fixed parameter ids.
fn linear_from(
    l: usize,
    fan_in: usize,
    fan_out: usize,
    weights: Vec<f32>,
    bias: Vec<f32>,
    device: &Device,
) -> Linear {
    let w =
        Tensor::<2>::from_data(TensorData::new(weights, [fan_in, fan_out]), device).require_grad();
    let b = Tensor::<1>::from_data(TensorData::new(bias, [fan_out]), device).require_grad();
    Linear {
        weight: Param::initialized(ParamId::from(PARAM_ID_BASE + 2 * l as u64), w),
        bias: Some(Param::initialized(
            ParamId::from(PARAM_ID_BASE + 2 * l as u64 + 1),
            b,
        )),
    }
}

/// An empty network, only used while the optimiser owns the real one.
fn placeholder(_device: &Device) -> ZetaNet {
    ZetaNet {
        layers: Vec::new(),
        slope: 0.0,
    }
}
