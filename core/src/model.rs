//! [`ConstraintModel`]: a validated, zero-copy view of a `.pucl` file, and its evaluation.
//!
//! Loading ([`ConstraintModel::from_bytes`]) checks the frame, decodes the body and validates every field
//! once. Afterwards evaluation cannot fail except for a bad *state* (wrong length, NaN/inf), which
//! [`ConstraintModel::is_feasible`] treats as infeasible.

use core::fmt;

use nalgebra::SVector;
use serde::{Deserialize, Serialize};

use crate::format::{
    split_frame, ModelError, ModelKind, Reader, F32_CHANNEL_LEN, HIDDEN_SHIFT, INT8_GROUP,
    INT8_GROUP_LEN, LANE_LIMIT, MAX_INPUTS, MAX_LAYERS, MAX_NAME_LEN, MAX_SCRATCH, MAX_STATE_DIM,
    MAX_WIDTH,
};
use crate::quant::{self, VerdictInfo};

/// The activation that follows a layer.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Activation {
    /// `y = x` (required for the output layer).
    Identity,
    /// `y = x` for `x ≥ 0`, `y = slope · x` otherwise; `0 ≤ slope ≤ 1` (`slope = 0` is ReLU).
    LeakyRelu {
        /// The slope for negative inputs.
        slope: f32,
    },
}

impl Activation {
    /// The slope applied to negative inputs (1 for [`Activation::Identity`]).
    pub fn negative_slope(self) -> f32 {
        match self {
            Activation::Identity => 1.0,
            Activation::LeakyRelu { slope } => slope,
        }
    }

    /// Applies the activation to `x`.
    #[inline]
    pub fn apply(self, x: f32) -> f32 {
        if x >= 0.0 {
            x
        } else {
            x * self.negative_slope()
        }
    }
}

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

/// One layer, borrowed from the file bytes.
#[derive(Clone, Copy, Debug)]
struct LayerView<'a> {
    in_dim: usize,
    out_dim: usize,
    activation: Activation,
    /// int8: per channel pair, `in_dim` weight words; f32: `out_dim × in_dim` f32 LE, row-major.
    weights: &'a [u8],
    /// int8: one 16-byte record per channel pair; f32: `out_dim` biases.
    channels: &'a [u8],
    /// int8 hidden layers: the requantisation shift `r`.
    shift: u32,
    /// int8 hidden layers: the LeakyReLU slope in units of `2^-31` (0 = ReLU).
    sigma: i32,
    /// int8: where the layer's vectors lie in the evaluation scratch (computed at load). The scratch is
    /// 16 groups of 4 slots. Hidden layers: the scratch is split after group `split` (`1 ..= 15`); the
    /// outputs are written from the start of the front part if `out_front`, else of the back part, and
    /// the inputs are read as pairs from pair `x_off` of the other part (`pairs` pairs are used). The
    /// output layer reads its inputs from slot `x_off` of the whole scratch.
    split: usize,
    out_front: bool,
    x_off: usize,
    pairs: usize,
    /// int8 output layer: its bias `q_b` (parsed at load).
    bias: i32,
}

const EMPTY_LAYER: LayerView<'static> = LayerView {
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
}

#[inline]
fn f32_at(b: &[u8], at: usize) -> f32 {
    match b.get(at..at + 4) {
        Some(&[a, b, c, d]) => f32::from_le_bytes([a, b, c, d]),
        _ => 0.0,
    }
}

#[inline]
fn i32_at(b: &[u8], at: usize) -> i32 {
    match b.get(at..at + 4) {
        Some(&[a, b, c, d]) => i32::from_le_bytes([a, b, c, d]),
        _ => 0,
    }
}

/// `s[from ..]`, total (empty when `from` is past the end).
#[inline(always)]
fn tail<T>(s: &[T], from: usize) -> &[T] {
    s.split_at(from.min(s.len())).1
}

/// `s[.. n]`, total (all of `s` when it is shorter).
#[inline(always)]
fn head<T>(s: &[T], n: usize) -> &[T] {
    s.split_at(n.min(s.len())).0
}

/// `n` rounded up to a multiple of [`INT8_GROUP`] (int8 layers write their outputs a group at a time).
const fn round4(n: usize) -> usize {
    n.next_multiple_of(INT8_GROUP)
}

fn valid_ratio(x: f32) -> bool {
    x.is_nan() || (0.0..=1.0).contains(&x)
}

fn name(r: &mut Reader<'_>) -> Result<(), ModelError> {
    let s: &str = r.take()?;
    if s.len() > MAX_NAME_LEN {
        return Err(ModelError::LimitsExceeded);
    }
    Ok(())
}

/// The biases `(b₀, b₁)` packed in an initial pair accumulator `(b₀ + 2^23) + b₁·2^24` (`|b₀| < 2^23`).
fn pair_biases(rec: &[u8], p: usize) -> (i64, i64) {
    let init = i64::from(i32_at(rec, 8 * p) as u32) | (i64::from(i32_at(rec, 8 * p + 4)) << 32);
    let low = init & 0xFF_FFFF;
    (low - (1 << 23), (init - low) >> 24)
}

/// Checks the int8 weights and records of one hidden layer (see `FORMAT.md`): every weight word splits
/// into two int8 weights in `[-127, 127]`; every channel's accumulator stays inside `±LANE_LIMIT` for
/// any inputs in `ACT_MIN ..= ACT_MAX`; multipliers are non-negative; padding channels are empty.
fn int8_hidden_ok(weights: &[u8], groups: &[u8], in_dim: usize, out_dim: usize) -> bool {
    let (words, _) = weights.as_chunks::<4>();
    let (records, _) = groups.as_chunks::<INT8_GROUP_LEN>();
    let n2 = in_dim.next_multiple_of(2);
    in_dim > 0
        && words
            .chunks_exact(2 * n2)
            .zip(records)
            .enumerate()
            .all(|(g, (rows, rec))| {
                (0..INT8_GROUP).all(|k| {
                    let (b0, b1) = pair_biases(rec, k / 2);
                    let mut sum = if k % 2 == 0 { b0 } else { b1 }.abs();
                    let mut ok = true;
                    // Word of channel pair k/2 for input i: at 4·(i/2)·... see FORMAT.md.
                    for (i, w) in rows.iter().skip(k / 2).step_by(2).enumerate() {
                        let (w0, w1) = quant::split_word(i32::from_le_bytes(*w));
                        ok &= w0.abs() <= 127 && w1.abs() <= 127;
                        ok &= i < in_dim || (w0, w1) == (0, 0);
                        sum += 1024 * i64::from(if k % 2 == 0 { w0 } else { w1 }.abs());
                    }
                    let mult = i32_at(rec, 16 + 4 * k);
                    let padding = INT8_GROUP * g + k >= out_dim;
                    ok && sum < i64::from(LANE_LIMIT)
                        && mult >= 0
                        && (!padding || (sum == 0 && mult == 0))
                })
            })
}

/// Checks the int8 output layer: i8 weights in `[-127, 127]` and `|b| + 1024·Σ|w| < LANE_LIMIT`.
fn int8_output_ok(weights: &[u8], bias: &[u8]) -> bool {
    let sum = weights
        .iter()
        .map(|&w| 1024 * i64::from((w as i8).unsigned_abs()))
        .sum::<i64>();
    weights.iter().all(|&w| w != 0x80)
        && sum + i64::from(i32_at(bias, 0)).abs() < i64::from(LANE_LIMIT)
}

impl<'a> ConstraintModel<'a> {
    /// Validates `bytes` as a `.pucl` file and returns a model that borrows them (no copy, no allocation).
    ///
    /// Every field is checked here — frame, CRC, dimensions, layer chaining, byte-string lengths, limits,
    /// finiteness of scales and weights, fixed-point multiplier and shift ranges, and consistency of the
    /// integer threshold — so that evaluating the model afterwards can never fail or overflow.
    pub fn from_bytes(bytes: &'a [u8]) -> Result<ConstraintModel<'a>, ModelError> {
        let body = split_frame(bytes)?;
        Self::from_body(body)
    }

    fn from_body(body: &'a [u8]) -> Result<ConstraintModel<'a>, ModelError> {
        let mut r = Reader::new(body);
        let kind = ModelKind::from_tag(r.take::<u8>()?).ok_or(ModelError::Malformed)?;
        let state_dim = r.count(MAX_STATE_DIM)?;
        let inputs = r.bytes()?;
        if inputs.is_empty() {
            return Err(ModelError::Malformed);
        }
        if inputs.len() > MAX_INPUTS {
            return Err(ModelError::LimitsExceeded);
        }
        if inputs.iter().any(|&i| i as usize >= state_dim) {
            return Err(ModelError::Malformed);
        }
        let n_in = inputs.len();
        let normalisation = r.bytes_exact(n_in * 8)?;
        for pair in normalisation.chunks_exact(8) {
            let (mean, scale) = (f32_at(pair, 0), f32_at(pair, 4));
            if !mean.is_finite() || !scale.is_finite() || scale == 0.0 {
                return Err(ModelError::Malformed);
            }
        }
        let input_range = r.bytes_exact(n_in * 8)?;
        for pair in input_range.chunks_exact(8) {
            let (lo, hi) = (f32_at(pair, 0), f32_at(pair, 4));
            let finite_ok = kind == ModelKind::F32 || (lo.is_finite() && hi.is_finite());
            if lo.is_nan() || hi.is_nan() || lo > hi || !finite_ok {
                return Err(ModelError::Malformed);
            }
        }
        // int8: per input the quantiser's affine map (a, b); f32: empty.
        let input_quant = r.bytes_exact(match kind {
            ModelKind::Int8 => n_in * 8,
            ModelKind::F32 => 0,
        })?;
        // int8: (a, b) must be exactly what the encoder computes from the normalisation and the
        // calibrated range (FORMAT.md, "Exact validation"): finite, a ≠ 0, finite step.
        for ((ab, ms), lh) in input_quant
            .chunks_exact(8)
            .zip(normalisation.chunks_exact(8))
            .zip(input_range.chunks_exact(8))
        {
            let map = quant::input_map(f32_at(ms, 0), f32_at(ms, 4), f32_at(lh, 0), f32_at(lh, 4))
                .map_err(|_| ModelError::Malformed)?;
            let same = |x: f32, y: f32| x.to_bits() == y.to_bits();
            if !(same(map.a, f32_at(ab, 0)) && same(map.b, f32_at(ab, 4))) {
                return Err(ModelError::Malformed);
            }
        }
        let logit_scale: f32 = r.take()?;
        match kind {
            ModelKind::Int8 if !quant::logit_scale_ok(logit_scale) => {
                return Err(ModelError::Malformed)
            }
            ModelKind::F32 if logit_scale != 0.0 => return Err(ModelError::Malformed),
            _ => {}
        }

        let layer_count = r.count(MAX_LAYERS)?;
        let mut layers = [EMPTY_LAYER; MAX_LAYERS];
        let mut in_dim = n_in;
        // int8 scratch layout: a layer's input vector starts at `back` (0: at the front).
        let mut back = 0usize;
        for (index, slot) in layers.iter_mut().take(layer_count).enumerate() {
            let last = index + 1 == layer_count;
            let out_dim = r.count(MAX_WIDTH)?;
            let activation: Activation = r.take()?;
            let slope = activation.negative_slope();
            if !(0.0..=1.0).contains(&slope) {
                return Err(ModelError::Malformed);
            }
            if last && (out_dim != 1 || activation != Activation::Identity) {
                return Err(ModelError::Malformed);
            }
            let weights = r.bytes_exact(kind.weights_len(in_dim, out_dim, last))?;
            let channels = r.bytes_exact(kind.channels_len(out_dim, last))?;
            let shift: u8 = r.take()?;
            match kind {
                ModelKind::F32 => {
                    let finite = |b: &[u8]| b.chunks_exact(4).all(|c| f32_at(c, 0).is_finite());
                    if !finite(weights) || !finite(channels) || shift != 0 {
                        return Err(ModelError::Malformed);
                    }
                }
                ModelKind::Int8 => {
                    let shift_ok = if last {
                        shift == 0
                    } else {
                        shift == HIDDEN_SHIFT
                    };
                    let values_ok = if last {
                        int8_output_ok(weights, channels)
                    } else {
                        int8_hidden_ok(weights, channels, in_dim, out_dim)
                    };
                    if !shift_ok || !values_ok {
                        return Err(ModelError::Malformed);
                    }
                    if !last && round4(in_dim) + round4(out_dim) > MAX_SCRATCH {
                        return Err(ModelError::LimitsExceeded);
                    }
                }
            }
            // Scratch layout, in groups of 4 slots: a layer whose inputs are at the front writes its
            // outputs to the last ⌈out⌉₄ slots; one whose inputs are at the back (at `back`) writes
            // them to the front. `⌈in⌉₄ + ⌈out⌉₄ ≤ 64` (checked above) keeps the two apart.
            let m4 = round4(out_dim);
            let (split, out_front, x_off) = if last {
                (0, false, back)
            } else if back == 0 {
                (MAX_SCRATCH.saturating_sub(m4) / INT8_GROUP, false, 0)
            } else {
                (m4 / INT8_GROUP, true, back.saturating_sub(m4) / 2)
            };
            back = if back == 0 {
                MAX_SCRATCH.saturating_sub(m4)
            } else {
                0
            };
            let bias = if last { i32_at(channels, 0) } else { 0 };
            *slot = LayerView {
                in_dim,
                out_dim,
                activation,
                weights,
                channels,
                shift: u32::from(shift),
                sigma: quant::sigma_of(slope),
                split,
                out_front,
                x_off,
                pairs: in_dim.div_ceil(2),
                bias,
            };
            in_dim = out_dim;
        }
        if kind == ModelKind::Int8 && round4(n_in) > MAX_SCRATCH {
            return Err(ModelError::LimitsExceeded);
        }

        let threshold: f32 = r.take()?;
        if !(threshold > 0.0 && threshold < 1.0) {
            return Err(ModelError::Malformed);
        }
        let threshold_int: i32 = r.take()?;
        let logit_error_bound: f32 = r.take()?;
        let logit_threshold = match kind {
            ModelKind::Int8 => {
                // Exact: T is recomputed as the encoder computed it, in f64, and must be equal.
                if quant::threshold_int_of(threshold, logit_scale) != Some(threshold_int) {
                    return Err(ModelError::Malformed);
                }
                let lambda = quant::logit_f64(threshold);
                // B is a claim of the encoder about the float model, which the file does not hold;
                // what can be checked is that it is finite and at least the term the encoder always
                // adds (10⁻⁶·(1 + |λ|)).
                if !(logit_error_bound.is_finite()
                    && logit_error_bound as f64 >= 1e-6 * (1.0 + libm::fabs(lambda)))
                {
                    return Err(ModelError::Malformed);
                }
                lambda as f32
            }
            ModelKind::F32 => libm::logf(threshold / (1.0 - threshold)),
        };
        match kind {
            ModelKind::Int8 => {}
            ModelKind::F32 => {
                if threshold_int != 0 || logit_error_bound != 0.0 {
                    return Err(ModelError::Malformed);
                }
            }
        }

        let env: &'a str = r.take()?;
        if env.len() > MAX_NAME_LEN {
            return Err(ModelError::LimitsExceeded);
        }
        let names_start = r.rest();
        let state_name_count = r.take::<u32>()? as usize;
        if state_name_count != 0 && state_name_count != state_dim {
            return Err(ModelError::Malformed);
        }
        for _ in 0..state_name_count {
            name(&mut r)?;
        }
        let names_len = names_start.len() - r.rest().len();
        let state_names = names_start.get(..names_len).ok_or(ModelError::Malformed)?;
        let seed: u64 = r.take()?;
        let float_iou: f32 = r.take()?;
        let quant_iou: f32 = r.take()?;
        let agreement: f32 = r.take()?;
        if !valid_ratio(float_iou) || !valid_ratio(quant_iou) || !valid_ratio(agreement) {
            return Err(ModelError::Malformed);
        }
        // Format v4: the conservative-verdict record. `members` is a u16 varint (a larger value does
        // not decode).
        let verdict = VerdictInfo {
            members: r.take()?,
            calibration: r.take()?,
            held_out_feasible: r.take()?,
            spread: r.take()?,
        };
        if !verdict.is_valid() {
            return Err(ModelError::Malformed);
        }
        if !r.is_empty() {
            return Err(ModelError::Malformed);
        }
        Ok(ConstraintModel {
            kind,
            state_dim,
            inputs,
            normalisation,
            input_range,
            input_quant,
            layers,
            layer_count,
            threshold,
            logit_threshold,
            threshold_int,
            logit_scale,
            logit_error_bound,
            env,
            state_name_count,
            state_names,
            seed,
            float_iou,
            quant_iou,
            agreement,
            verdict,
        })
    }

    // ----------------------------------------------------------------------------------------------
    // Evaluation
    // ----------------------------------------------------------------------------------------------

    /// `true` when `state` is feasible: `ζθ(state) > d`.
    ///
    /// Fail-safe: a state of the wrong length or with a NaN/infinite entry is **infeasible**.
    /// For int8 models the verdict is an integer comparison of the output accumulator with the integer
    /// threshold; no floating point is used after the inputs are quantised.
    #[inline]
    pub fn is_feasible(&self, state: &[f32]) -> bool {
        matches!(self.check(state), Ok(true))
    }

    /// Like [`is_feasible`](Self::is_feasible) but reports why a state could not be evaluated.
    #[inline]
    pub fn check(&self, state: &[f32]) -> Result<bool, StateError> {
        self.validate_state(state)?;
        match self.kind {
            ModelKind::Int8 => Ok(self.int8_feasible(state)),
            ModelKind::F32 => self.f32_check(state),
        }
    }

    /// The f32 verdict, out of line so that the int8 path of [`check`](Self::check) stays a tail call.
    #[inline(never)]
    fn f32_check(&self, state: &[f32]) -> Result<bool, StateError> {
        Ok(self.finite_f32_logit(state)? > self.logit_threshold)
    }

    /// The f32 logit, or [`StateError::Overflow`] when it is not finite. An overflow anywhere in the
    /// network makes the logit non-finite: every output of a layer is a dot product over all of its
    /// inputs, and an infinite input gives an infinite or NaN term (`∞·0` is NaN), so one finiteness
    /// test of the result covers every intermediate value.
    fn finite_f32_logit(&self, state: &[f32]) -> Result<f32, StateError> {
        let l = self.f32_logit(state);
        if l.is_finite() {
            Ok(l)
        } else {
            Err(StateError::Overflow)
        }
    }

    /// The feasibility probability `ζθ(state) = sigmoid(logit)`, in `[0, 1]` (never NaN).
    ///
    /// Informative only: it is computed in f32, so for states within rounding distance of the threshold
    /// it may compare with `d` differently from the verdict; decide with [`is_feasible`](Self::is_feasible)
    /// or [`check`](Self::check). f32 models whose arithmetic overflows return [`StateError::Overflow`].
    pub fn feasibility(&self, state: &[f32]) -> Result<f32, StateError> {
        let l = self.logit(state)?;
        Ok(1.0 / (1.0 + libm::expf(-l)))
    }

    /// The network's output logit for `state` (for int8 models: the output accumulator times
    /// [`logit_scale`](Self::logit_scale)).
    pub fn logit(&self, state: &[f32]) -> Result<f32, StateError> {
        self.validate_state(state)?;
        Ok(match self.kind {
            // Finite: |A| < 2^23 and ℓ·2^23 is finite (checked at load).
            ModelKind::Int8 => self.int8_accumulator(state) as f32 * self.logit_scale,
            ModelKind::F32 => self.finite_f32_logit(state)?,
        })
    }

    /// int8 models: the raw int32 output accumulator for `state` (`None` for f32 models). The state is
    /// feasible iff this is `≥` [`threshold_int`](Self::threshold_int).
    pub fn accumulator(&self, state: &[f32]) -> Result<Option<i32>, StateError> {
        self.validate_state(state)?;
        Ok(match self.kind {
            ModelKind::Int8 => Some(self.int8_accumulator(state)),
            ModelKind::F32 => None,
        })
    }

    fn validate_state(&self, state: &[f32]) -> Result<(), StateError> {
        if state.len() != self.state_dim {
            return Err(StateError::WrongLength {
                expected: self.state_dim,
                found: state.len(),
            });
        }
        match state.iter().position(|v| !v.is_finite()) {
            Some(index) => Err(StateError::NotFinite { index }),
            None => Ok(()),
        }
    }

    /// `int8_accumulator(state) >= threshold_int`, with the compare inside: the call from `is_feasible` is
    /// then a tail call (no stack frame of its own in the caller).
    #[inline(never)]
    fn int8_feasible(&self, state: &[f32]) -> bool {
        self.int8_kernel(state) >= self.threshold_int
    }

    #[inline(never)]
    fn int8_accumulator(&self, state: &[f32]) -> i32 {
        self.int8_kernel(state)
    }

    #[inline(always)]
    fn int8_kernel(&self, state: &[f32]) -> i32 {
        // One scratch of i16 activations, 16 groups of 4: a layer reads its inputs at one end and writes
        // its outputs, four at a time, at the other (`⌈in_dim⌉₄ + ⌈out_dim⌉₄ ≤ MAX_SCRATCH`, checked at
        // load). Every slot read is written first (inputs, then each layer's outputs), except an odd
        // layer input's padding slot, whose weights are zero: any value will do. `black_box` keeps LLVM
        // from turning this fill into a call of `memclr` (174 bytes of flash on Cortex-M4).
        //
        // Every step below is total: lengths come from the slices (`zip`), the split index is masked
        // into range and sub-slices are taken with clamped indices, so the kernel has no failure to
        // report (the loader makes the layout the intended one).
        let fill = core::hint::black_box([0i16; INT8_GROUP]);
        let mut scratch = [fill; MAX_SCRATCH / INT8_GROUP];
        let (coeffs, _) = self.input_quant.as_chunks::<8>();
        for (q, (&idx, ab)) in scratch
            .as_flattened_mut()
            .iter_mut()
            .zip(self.inputs.iter().zip(coeffs))
        {
            let s = state.get(idx as usize).copied().unwrap_or(0.0);
            let (a, b) = (f32_at(ab, 0), f32_at(ab, 4));
            *q = quant::quantise_input(s, a, b);
        }
        let hidden = self.layer_count.saturating_sub(1);
        for l in self.layers.iter().take(hidden) {
            // `split & 15 < 16`: never out of range (the loader stores 1 ..= 15).
            let (lo, hi) = scratch.split_at_mut(l.split & (MAX_SCRATCH / INT8_GROUP - 1));
            let (x, y) = if l.out_front { (&*hi, lo) } else { (&*lo, hi) };
            let (pairs, _) = x.as_flattened().as_chunks::<2>();
            let x = head(tail(pairs, l.x_off), l.pairs);
            quant::hidden_layer_i8(l.weights, l.channels, l.sigma, x, y);
        }
        let last = &self.layers[hidden.min(MAX_LAYERS - 1)];
        let x = head(tail(scratch.as_flattened(), last.x_off), last.in_dim);
        quant::output_i8(last.weights, last.bias, x)
    }

    fn f32_logit(&self, state: &[f32]) -> f32 {
        type Buf = SVector<f32, MAX_WIDTH>;
        let mut x = Buf::zeros();
        for (v, u) in x.iter_mut().zip(
            self.inputs
                .iter()
                .zip(self.normalisation.chunks_exact(8))
                .map(|(&idx, ms)| {
                    let s = state.get(idx as usize).copied().unwrap_or(0.0);
                    (s - f32_at(ms, 0)) * f32_at(ms, 4)
                }),
        ) {
            *v = u;
        }
        let mut row = Buf::zeros();
        for layer in self.layers.iter().take(self.layer_count) {
            let n = layer.in_dim.clamp(1, MAX_WIDTH);
            let mut y = Buf::zeros();
            let rows = layer.weights.chunks_exact(n * 4);
            let biases = layer.channels.chunks_exact(F32_CHANNEL_LEN);
            for (out, (w, bias)) in y.iter_mut().zip(rows.zip(biases)) {
                for (r, c) in row.iter_mut().zip(w.chunks_exact(4)) {
                    *r = f32_at(c, 0);
                }
                let z = row.rows(0, n).dot(&x.rows(0, n)) + f32_at(bias, 0);
                *out = layer.activation.apply(z);
            }
            x = y;
        }
        x[0]
    }

    // ----------------------------------------------------------------------------------------------
    // Accessors
    // ----------------------------------------------------------------------------------------------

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
        (i < self.layer_count).then(|| {
            let l = &self.layers[i];
            Layer {
                kind: self.kind,
                in_dim: l.in_dim,
                out_dim: l.out_dim,
                activation: l.activation,
                weights: l.weights,
                channels: l.channels,
                shift: l.shift as u8,
            }
        })
    }

    /// The threshold `d`: a state is feasible when `ζθ(s) > d`, infeasible when `ζθ(s) ≤ d`.
    pub fn threshold(&self) -> f32 {
        self.threshold
    }

    /// `logit(d) = ln(d / (1 − d))`, the threshold in the logit domain.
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
        let mut r = Reader::new(self.state_names);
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

/// A read-only view of one stored layer of a [`ConstraintModel`].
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

impl Layer<'_> {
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
                let (w0, w1) = quant::split_word(i32_at(self.weights.get(at..at + 4)?, 0));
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
