//! The encoder's input: a float MLP borrowed from the caller ([`FloatModelSpec`], [`FloatLayer`]) and the
//! [`Metadata`] recorded with it, each with the validation both encoders run first.

use crate::format::{
    is_ratio, Activation, ModelError, MAX_INPUTS, MAX_LAYERS, MAX_NAME_LEN, MAX_STATE_DIM,
    MAX_WIDTH,
};
use crate::verdict::VerdictInfo;

/// How a [`FloatLayer`]'s weight slice is laid out.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WeightLayout {
    /// `weights[o * in_dim + i]` (PyTorch `nn.Linear.weight`).
    OutIn,
    /// `weights[i * out_dim + o]` (burn `Linear` weight, `[d_input, d_output]`).
    InOut,
}

/// One dense layer of a float MLP, borrowed from the caller.
#[derive(Clone, Copy, Debug)]
pub struct FloatLayer<'a> {
    /// Number of inputs.
    pub in_dim: usize,
    /// Number of outputs.
    pub out_dim: usize,
    /// `in_dim · out_dim` weights in `layout` order.
    pub weights: &'a [f32],
    /// The order of `weights`.
    pub layout: WeightLayout,
    /// `out_dim` biases.
    pub bias: &'a [f32],
    /// The activation after the layer ([`Activation::Identity`] for the output layer).
    pub activation: Activation,
}

impl FloatLayer<'_> {
    /// The weight from input `i` to output `o` (0 when out of range).
    pub fn weight(&self, o: usize, i: usize) -> f32 {
        let k = match self.layout {
            WeightLayout::OutIn => o * self.in_dim + i,
            WeightLayout::InOut => i * self.out_dim + o,
        };
        self.weights.get(k).copied().unwrap_or(0.0)
    }

    /// The bias of output `o` (0 when out of range).
    pub(crate) fn bias(&self, o: usize) -> f32 {
        self.bias.get(o).copied().unwrap_or(0.0)
    }
}

/// A float constraint MLP `state → logit`, borrowed from the caller; the input of the quantiser.
#[derive(Clone, Copy, Debug)]
pub struct FloatModelSpec<'a> {
    /// Length of the states the model evaluates.
    pub state_dim: usize,
    /// Indices of the state entries the network reads, in input order.
    pub inputs: &'a [usize],
    /// Per-input normalisation mean: the network sees `(s − mean) · scale`.
    pub mean: &'a [f32],
    /// Per-input normalisation scale (non-zero).
    pub scale: &'a [f32],
    /// The layers; the last has one output and [`Activation::Identity`].
    pub layers: &'a [FloatLayer<'a>],
    /// The threshold `d ∈ (0, 1)`: feasible iff `sigmoid(logit) > d`.
    pub threshold: f32,
}

impl FloatModelSpec<'_> {
    /// Checks dimensions, chaining, limits and finiteness (`InvalidSpec` / `LimitsExceeded`).
    pub fn validate(&self) -> Result<(), ModelError> {
        use ModelError::{InvalidSpec, LimitsExceeded};
        let n_in = self.inputs.len();
        if self.state_dim == 0 || n_in == 0 || self.layers.is_empty() {
            return Err(InvalidSpec);
        }
        if self.state_dim > MAX_STATE_DIM || n_in > MAX_INPUTS || self.layers.len() > MAX_LAYERS {
            return Err(LimitsExceeded);
        }
        if self.inputs.iter().any(|&i| i >= self.state_dim)
            || self.mean.len() != n_in
            || self.scale.len() != n_in
            || self.mean.iter().any(|m| !m.is_finite())
            || self.scale.iter().any(|s| !s.is_finite() || *s == 0.0)
            || !(self.threshold > 0.0 && self.threshold < 1.0)
        {
            return Err(InvalidSpec);
        }
        let mut in_dim = n_in;
        for (k, l) in self.layers.iter().enumerate() {
            let last = k + 1 == self.layers.len();
            if l.out_dim > MAX_WIDTH {
                return Err(LimitsExceeded);
            }
            let slope = l.activation.negative_slope();
            if l.in_dim != in_dim
                || l.out_dim == 0
                || l.weights.len() != l.in_dim * l.out_dim
                || l.bias.len() != l.out_dim
                || l.weights.iter().chain(l.bias).any(|v| !v.is_finite())
                || !(0.0..=1.0).contains(&slope)
                || (last && (l.out_dim != 1 || l.activation != Activation::Identity))
            {
                return Err(InvalidSpec);
            }
            in_dim = l.out_dim;
        }
        Ok(())
    }
}

/// Metadata recorded in a `.pucl` file.
#[derive(Clone, Copy, Debug)]
pub struct Metadata<'a> {
    /// Environment name (at most [`MAX_NAME_LEN`] bytes).
    pub env: &'a str,
    /// Names of the state entries: empty, or one per state entry (each at most [`MAX_NAME_LEN`] bytes).
    pub state_names: &'a [&'a str],
    /// Training seed.
    pub seed: u64,
    /// IoU of the float model (NaN if unknown).
    pub float_iou: f32,
    /// IoU of the quantised model (NaN if unknown).
    pub quant_iou: f32,
    /// Fraction of states where float and int8 verdicts agree (NaN if unknown).
    pub agreement: f32,
    /// How the verdict was made conservative ([`VerdictInfo::PLAIN`] for a plain model).
    pub verdict: VerdictInfo,
}

impl<'a> Metadata<'a> {
    /// Metadata with the given names and seed, unknown (NaN) figures and a plain verdict
    /// ([`VerdictInfo::PLAIN`]).
    pub const fn new(env: &'a str, state_names: &'a [&'a str], seed: u64) -> Self {
        Metadata {
            env,
            state_names,
            seed,
            float_iou: f32::NAN,
            quant_iou: f32::NAN,
            agreement: f32::NAN,
            verdict: VerdictInfo::PLAIN,
        }
    }

    /// Checks name lengths, the state name count and the figures (`LimitsExceeded` / `InvalidSpec`).
    pub(crate) fn validate(&self, state_dim: usize) -> Result<(), ModelError> {
        if self.env.len() > MAX_NAME_LEN || self.state_names.iter().any(|n| n.len() > MAX_NAME_LEN)
        {
            return Err(ModelError::LimitsExceeded);
        }
        if !(self.state_names.is_empty() || self.state_names.len() == state_dim)
            || !is_ratio(self.float_iou)
            || !is_ratio(self.quant_iou)
            || !is_ratio(self.agreement)
            || !self.verdict.is_valid()
        {
            return Err(ModelError::InvalidSpec);
        }
        Ok(())
    }
}
