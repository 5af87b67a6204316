//! One stored layer: [`LayerView`] (what the loader found and the evaluation reads, crate-internal), and
//! its public read-only view [`Layer`] with its [`Channel`]s, for tools that print or check a model.

use crate::format::{
    f32_at, i32_at, Activation, ModelKind, F32_CHANNEL_LEN, INT8_GROUP, INT8_GROUP_LEN,
};
use crate::kernel::split_word;

/// One layer as the loader found it, borrowed from the file bytes: what the evaluation reads.
#[derive(Clone, Copy, Debug)]
pub(super) struct LayerView<'a> {
    pub(super) in_dim: usize,
    pub(super) out_dim: usize,
    pub(super) activation: Activation,
    /// The stored weights (`FORMAT.md`, "Layer"). f32: `out_dim × in_dim` f32 LE, row-major. int8 output
    /// layer: `in_dim` i8. int8 hidden layers: per group of four channels and per pair of inputs
    /// `(i, i+1)` the four words `W₀₁(i), W₂₃(i), W₀₁(i+1), W₂₃(i+1)` (i32 LE, `W_cd(i) = w[c,i] +
    /// w[d,i]·2^24`), `⌈out_dim/4⌉ · ⌈in_dim⌉₂ · 8` bytes.
    pub(super) weights: &'a [u8],
    /// The per-channel records. f32: `out_dim` biases f32. int8 output layer: its bias, i32. int8 hidden
    /// layers: one 32-byte record per group of four channels (two initial pair accumulators i64, four
    /// multipliers i32).
    pub(super) channels: &'a [u8],
    /// The stored `shift` byte: 32 ([`HIDDEN_SHIFT`](crate::format::HIDDEN_SHIFT)) for int8 hidden
    /// layers, 0 otherwise.
    pub(super) shift: u32,
    /// int8 hidden layers: the LeakyReLU slope in units of `2^-31` (0 = ReLU; computed at load).
    pub(super) sigma: i32,
    /// int8: where the layer's vectors lie in the evaluation scratch (computed at load). The scratch is
    /// 16 groups of 4 slots. Hidden layers: the scratch is split after group `split` (`1 ..= 15`); the
    /// outputs are written from the start of the front part if `out_front`, else of the back part, and
    /// the inputs are read as pairs from pair `x_off` of the other part (`pairs` pairs are used). The
    /// output layer reads its inputs from slot `x_off` of the whole scratch.
    pub(super) split: usize,
    pub(super) out_front: bool,
    pub(super) x_off: usize,
    pub(super) pairs: usize,
    /// int8 output layer: its bias `q_b` (parsed at load).
    pub(super) bias: i32,
}

/// The value of unused layer slots.
pub(super) const EMPTY_LAYER: LayerView<'static> = LayerView {
    in_dim: 0,
    out_dim: 0,
    activation: Activation::Identity,
    weights: &[],
    channels: &[],
    shift: 0,
    sigma: 0,
    split: 0,
    out_front: false,
    x_off: 0,
    pairs: 0,
    bias: 0,
};

/// The biases `(b₀, b₁)` packed in the initial pair accumulator `p` of an int8 group record,
/// `(b₀ + 2^23) + b₁·2^24` (`|b₀| < 2^23`).
pub(super) fn pair_biases(rec: &[u8], p: usize) -> (i64, i64) {
    let init = i64::from(i32_at(rec, 8 * p) as u32) | (i64::from(i32_at(rec, 8 * p + 4)) << 32);
    let low = init & 0xFF_FFFF;
    (low - (1 << 23), (init - low) >> 24)
}

/// A read-only view of one stored layer of a [`ConstraintModel`](crate::ConstraintModel).
#[derive(Clone, Copy, Debug)]
pub struct Layer<'a> {
    kind: ModelKind,
    in_dim: usize,
    out_dim: usize,
    activation: Activation,
    weights: &'a [u8],
    channels: &'a [u8],
    shift: u8,
}

/// The stored parameters of one output channel of a layer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Channel {
    /// An int8 channel: the accumulator is `bias + Σ_i w[i]·q[i]`; a hidden layer's activation is
    /// `round(acc · mult · 2^-shift)` (see [`Layer::shift`], 32) before the activation function.
    Int8 {
        /// Bias in accumulator units.
        bias: i32,
        /// Fixed-point multiplier of the requantisation (0 for the output layer).
        mult: i32,
    },
    /// An f32 channel: its bias.
    F32 {
        /// The bias.
        bias: f32,
    },
}

impl<'a> Layer<'a> {
    /// The public view of a loaded layer of a model of `kind`.
    pub(super) fn new(kind: ModelKind, l: &LayerView<'a>) -> Self {
        Layer {
            kind,
            in_dim: l.in_dim,
            out_dim: l.out_dim,
            activation: l.activation,
            weights: l.weights,
            channels: l.channels,
            shift: l.shift as u8,
        }
    }

    /// Number of inputs.
    pub fn in_dim(&self) -> usize {
        self.in_dim
    }

    /// Number of outputs.
    pub fn out_dim(&self) -> usize {
        self.out_dim
    }

    /// The activation after the layer.
    pub fn activation(&self) -> Activation {
        self.activation
    }

    /// int8 hidden layers: the exponent of the multipliers, always 32 (activation `= round(acc·mult·2^-32)`);
    /// 0 for the output layer and for f32 models.
    pub fn shift(&self) -> u8 {
        self.shift
    }

    /// The stored weight from input `i` to output `o`: the int8 value (as f32) for int8 models, the
    /// weight itself for f32 models; `None` out of range.
    pub fn stored_weight(&self, o: usize, i: usize) -> Option<f32> {
        if o >= self.out_dim || i >= self.in_dim {
            return None;
        }
        match self.kind {
            ModelKind::Int8 if self.shift == 0 => self.weights.get(i).map(|&w| w as i8 as f32),
            ModelKind::Int8 => {
                let (g, k) = (o / INT8_GROUP, o % INT8_GROUP);
                let n2 = self.in_dim.next_multiple_of(2);
                let at = 8 * (g * n2 + 2 * (i / 2)) + 8 * (i % 2) + 4 * (k / 2);
                let (w0, w1) = split_word(i32_at(self.weights.get(at..at + 4)?, 0));
                Some(if k % 2 == 0 { w0 } else { w1 } as f32)
            }
            ModelKind::F32 => Some(f32_at(self.weights, 4 * (o * self.in_dim + i))),
        }
    }

    /// The parameters of output channel `o`; `None` out of range.
    pub fn channel(&self, o: usize) -> Option<Channel> {
        if o >= self.out_dim {
            return None;
        }
        Some(match self.kind {
            ModelKind::Int8 if self.shift == 0 => Channel::Int8 {
                bias: i32_at(self.channels, 0),
                mult: 0,
            },
            ModelKind::Int8 => {
                let (g, k) = (o / INT8_GROUP, o % INT8_GROUP);
                let rec = self
                    .channels
                    .get(g * INT8_GROUP_LEN..(g + 1) * INT8_GROUP_LEN)?;
                let (b0, b1) = pair_biases(rec, k / 2);
                Channel::Int8 {
                    bias: if k % 2 == 0 { b0 } else { b1 } as i32,
                    mult: i32_at(rec, 16 + 4 * k),
                }
            }
            ModelKind::F32 => Channel::F32 {
                bias: f32_at(self.channels, o * F32_CHANNEL_LEN),
            },
        })
    }
}
