//! [`ConstraintModel`]: a validated, zero-copy view of a `.pucl` file, and its evaluation.
//!
//! Loading ([`ConstraintModel::from_bytes`]) checks the frame, decodes the body and validates every field
//! once. Afterwards evaluation cannot fail except for a bad *state* (wrong length, NaN/inf), which
//! [`ConstraintModel::is_feasible`] treats as infeasible.
//!
//! Files: `load.rs` loading and validation; `eval.rs` the verdict and the logit (int8 kernel driver, f32
//! forward pass); `host.rs` [`HostModel`] and the batch kernel of x86-64 and AArch64 (decoded weight
//! table, vector lanes); `layer.rs` one stored layer and its public view [`Layer`]; this file the model type,
//! its accessors, [`StateError`] and [`StateNames`].

mod eval;
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
mod host;
mod layer;
mod load;

use core::fmt;

#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
pub use host::{HostLanes, HostModel, HOST_F32_CAPACITY};
pub use layer::{Channel, Layer};

use crate::format::{f32_at, Activation, ModelKind, Reader, MAX_LAYERS};
use crate::kernel;
use crate::verdict::VerdictInfo;
use layer::LayerView;

/// Why a state cannot be evaluated.
#[non_exhaustive]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum StateError {
    /// The state does not have the model's state dimension.
    WrongLength {
        /// The model's state dimension.
        expected: usize,
        /// The length of the state passed in.
        found: usize,
    },
    /// The state entry at `index` is NaN or infinite.
    NotFinite {
        /// Index of the first non-finite entry.
        index: usize,
    },
    /// f32 models: the network's f32 arithmetic overflowed for this (finite) state, so its logit is
    /// infinite or NaN. The state is infeasible; no logit or probability is returned.
    Overflow,
}

impl fmt::Display for StateError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StateError::WrongLength { expected, found } => {
                write!(f, "state has {found} entries, the model expects {expected}")
            }
            StateError::NotFinite { index } => write!(f, "state entry {index} is NaN or infinite"),
            StateError::Overflow => {
                f.write_str("the model's f32 arithmetic overflowed for this state")
            }
        }
    }
}

impl core::error::Error for StateError {}

/// A learned constraint model ζθ, validated and borrowed in place from the bytes of a `.pucl` file.
///
/// The model reads the state entries [`inputs`](Self::inputs) of a state of length
/// [`state_dim`](Self::state_dim), normalises them, runs the MLP to one logit and calls the state feasible
/// when `logit > logit(d)`, i.e. `ζθ(s) = sigmoid(logit) > d` with `d` = [`threshold`](Self::threshold)
/// (a state is infeasible when `ζθ(s) ≤ d`).
#[derive(Clone, Debug)]
pub struct ConstraintModel<'a> {
    kind: ModelKind,
    state_dim: usize,
    inputs: &'a [u8],
    normalisation: &'a [u8],
    input_range: &'a [u8],
    input_quant: &'a [u8],
    layers: [LayerView<'a>; MAX_LAYERS],
    layer_count: usize,
    threshold: f32,
    logit_threshold: f32,
    threshold_int: i32,
    logit_scale: f32,
    logit_error_bound: f32,
    env: &'a str,
    state_name_count: usize,
    state_names: &'a [u8],
    seed: u64,
    float_iou: f32,
    quant_iou: f32,
    agreement: f32,
    verdict: VerdictInfo,
    /// An int8 network of the point robots' shape (≤ 2 inputs → 16 → 16 → 1) as the fixed-size
    /// views `kernel::net_2x16` reads (found at load; `None` for other networks).
    net_2x16: Option<kernel::Net2x16<'a>>,
}

impl<'a> ConstraintModel<'a> {
    /// The arithmetic of this model.
    pub fn kind(&self) -> ModelKind {
        self.kind
    }

    /// The length of the states this model evaluates.
    pub fn state_dim(&self) -> usize {
        self.state_dim
    }

    /// The indices of the state entries the network reads, in input order (e.g. `[0, 1]` = x, y of
    /// `[x, y, ψ]`).
    pub fn inputs(&self) -> &'a [u8] {
        self.inputs
    }

    /// The normalisation `(mean, scale)` of network input `j`: the network sees `(s − mean) · scale`.
    pub fn normalisation(&self, j: usize) -> Option<(f32, f32)> {
        let b = self.normalisation.get(j * 8..j * 8 + 8)?;
        Some((f32_at(b, 0), f32_at(b, 4)))
    }

    /// The calibrated range `(lo, hi)` of network input `j`, in state units (±∞ for f32 models exported
    /// without calibration). The int8 error bound holds for states whose inputs lie in these ranges.
    pub fn input_range(&self, j: usize) -> Option<(f32, f32)> {
        let b = self.input_range.get(j * 8..j * 8 + 8)?;
        Some((f32_at(b, 0), f32_at(b, 4)))
    }

    /// `true` when every network input of `state` lies in its calibrated [`input_range`](Self::input_range)
    /// (and the state has the right length and is finite).
    pub fn in_calibrated_range(&self, state: &[f32]) -> bool {
        self.validate_state(state).is_ok()
            && self
                .inputs
                .iter()
                .zip(self.input_range.chunks_exact(8))
                .all(|(&idx, r)| {
                    let s = state.get(idx as usize).copied().unwrap_or(f32::NAN);
                    s >= f32_at(r, 0) && s <= f32_at(r, 4)
                })
    }

    /// int8 models: the largest quantisation step of the network inputs, in normalised input units
    /// (each input has its own step, see [`input_quantisation`](Self::input_quantisation); `None` for f32
    /// models).
    pub fn input_scale(&self) -> Option<f32> {
        (self.kind == ModelKind::Int8).then(|| {
            (0..self.inputs.len())
                .filter_map(|j| Some(self.normalisation(j)?.1 / self.input_quantisation(j)?.0))
                .fold(0.0f32, |m, s| m.max(libm::fabsf(s)))
        })
    }

    /// int8 models: the affine map `(a, b)` that quantises network input `j`: `t = s·a + b` (f32), then
    /// `q = clamp(trunc(t), 0, 2047) − 1024`. `None` for f32 models or `j` out of range.
    pub fn input_quantisation(&self, j: usize) -> Option<(f32, f32)> {
        let b = self.input_quant.get(j * 8..j * 8 + 8)?;
        Some((f32_at(b, 0), f32_at(b, 4)))
    }

    /// The number of layers (hidden layers plus the output layer).
    pub fn layer_count(&self) -> usize {
        self.layer_count
    }

    /// `(in_dim, out_dim, activation)` of layer `i`.
    pub fn layer_shape(&self, i: usize) -> Option<(usize, usize, Activation)> {
        let l = self.layers.get(i).filter(|_| i < self.layer_count)?;
        Some((l.in_dim, l.out_dim, l.activation))
    }

    /// A read-only view of layer `i` (its raw stored weights and per-channel parameters), for tools that
    /// print or check a model; `None` when `i >= layer_count()`.
    pub fn layer(&self, i: usize) -> Option<Layer<'a>> {
        let l = self.layers.get(i).filter(|_| i < self.layer_count)?;
        Some(Layer::new(self.kind, l))
    }

    /// The threshold `d`: a state is feasible when `ζθ(s) > d`, infeasible when `ζθ(s) ≤ d`.
    pub fn threshold(&self) -> f32 {
        self.threshold
    }

    /// `logit(d) = ln(d / (1 − d))`, the threshold in the logit domain:
    /// [`threshold_logit`](crate::threshold_logit)`(d)`, computed in f64 and rounded to f32.
    pub fn logit_threshold(&self) -> f32 {
        self.logit_threshold
    }

    /// int8 models: the integer threshold `T` on the output accumulator (`None` for f32 models).
    pub fn threshold_int(&self) -> Option<i32> {
        (self.kind == ModelKind::Int8).then_some(self.threshold_int)
    }

    /// int8 models: the real value of one unit of the output accumulator (`None` for f32 models).
    pub fn logit_scale(&self) -> Option<f32> {
        (self.kind == ModelKind::Int8).then_some(self.logit_scale)
    }

    /// int8 models: the documented quantisation error bound `B` on the final logit (`None` for f32).
    ///
    /// For every state whose inputs lie in the [calibrated ranges](Self::input_range),
    /// `|logit_int8 − logit_float| ≤ B`, where `logit_float` is the float model this file was quantised
    /// from; so the int8 and float verdicts agree whenever `|logit_float − logit(d)| > B`
    /// (see `FORMAT.md`, "Error bound").
    pub fn logit_error_bound(&self) -> Option<f32> {
        (self.kind == ModelKind::Int8).then_some(self.logit_error_bound)
    }

    /// The environment name recorded at export.
    pub fn env(&self) -> &'a str {
        self.env
    }

    /// The names of the state entries (empty when none were recorded).
    pub fn state_names(&self) -> StateNames<'a> {
        let mut r = Reader::new(self.state_names, 0);
        let _ = r.take::<u32>();
        StateNames {
            reader: r,
            left: self.state_name_count,
        }
    }

    /// The training seed recorded at export.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// IoU of the float model measured at export (NaN if unknown).
    pub fn float_iou(&self) -> f32 {
        self.float_iou
    }

    /// IoU of the quantised model measured at export (NaN if unknown).
    pub fn quant_iou(&self) -> f32 {
        self.quant_iou
    }

    /// Fraction of states on which the float and int8 verdicts agreed at export (NaN if unknown).
    pub fn agreement(&self) -> f32 {
        self.agreement
    }

    /// The conservative-verdict record of the file: how many ensemble members the verdict was distilled
    /// from, their calibration and what the trainer measured ([`VerdictInfo::PLAIN`] for a plain model).
    pub fn verdict(&self) -> VerdictInfo {
        self.verdict
    }

    /// Whether [`is_feasible`](Self::is_feasible) runs the fixed kernel of the point robots' shape
    /// (int8, ≤ 2 inputs → 16 → 16 → 1), which reads the weight sections as words in place: true for
    /// such a model loaded from a 4-aligned buffer (`FORMAT.md`, "Alignment"). Other networks, and any
    /// model in a buffer off a multiple of 4, take the general layer loop: the same verdicts, slower.
    pub fn reads_words_in_place(&self) -> bool {
        self.net_2x16.is_some()
    }

    /// Whether every hidden layer's requantisation multipliers and slope are *short* (at most 8
    /// significant bits, as this crate's quantiser writes them: `FORMAT.md`, "Exact validation"):
    /// true for int8 files of this crate's encoder, false for f32 models and files of earlier
    /// encoders. No verdict depends on it; where the fixed kernel runs (`reads_words_in_place`),
    /// ARMv6-M then requantises with one 32-bit multiply per rounding instead of four 16×16-bit
    /// products, and `HostModel`'s AVX-512 batch in 32-bit lanes.
    pub fn has_short_multipliers(&self) -> bool {
        let short_channels = |i| {
            self.layer(i).is_some_and(|l| {
                (0..l.out_dim()).all(|o| {
                    matches!(l.channel(o), Some(crate::Channel::Int8 { mult, .. })
                        if kernel::Short::of(mult).is_some())
                })
            })
        };
        let hidden = self.layer_count.saturating_sub(1);
        self.kind == ModelKind::Int8
            && (self.layers.iter().take(hidden).enumerate())
                .all(|(i, v)| kernel::Short::of_sigma(v.sigma).is_some() && short_channels(i))
    }
}

/// Iterator over the recorded state names of a model.
#[derive(Clone)]
pub struct StateNames<'a> {
    reader: Reader<'a>,
    left: usize,
}

impl<'a> Iterator for StateNames<'a> {
    type Item = &'a str;

    fn next(&mut self) -> Option<&'a str> {
        if self.left == 0 {
            return None;
        }
        self.left -= 1;
        self.reader.take::<&'a str>().ok()
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        (0, Some(self.left))
    }
}
