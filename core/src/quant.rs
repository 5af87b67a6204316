//! Integer arithmetic of int8 models, and the quantiser/encoder that writes `.pucl` files.
//!
//! # Runtime kernels
//! [`quantise_input`], the group dot products and [`requantise`] are the whole int8 arithmetic: inputs
//! quantised to 11 bits, exact i32 accumulation of int8 × 11-bit products — two channels share one
//! 64-bit multiply-accumulate, their weights packed in one word `w₀ + w₁·2^24` (see [`split_word`]) — then
//! per channel a fixed-point multiplier `m·2^-32` with round-half-up (Cortex-M4: one `smmulr`) and the
//! activation (LeakyReLU: negative values are multiplied by the slope and rounded again), clamped to
//! 11 bits. On ARMv6-M (no 64-bit multiply) the same sums are formed with 32-bit multiplies and
//! [`mul_hi_round`] uses 16×16-bit products; the results are bit-identical.
//!
//! # Encoding (std or no_std callers, no allocation)
//! Describe a float MLP with [`FloatModelSpec`] (borrowed `f32` slices), then call [`encode_f32`] or
//! [`encode_int8`] with an output buffer ([`encoded_len_bound`] gives a sufficient size). Load the result
//! with [`ConstraintModel::from_bytes`](crate::ConstraintModel::from_bytes) to evaluate it, e.g. to
//! measure agreement between the two files; re-encode with the measured figures in [`Metadata`]
//! (encoding is deterministic).
//!
//! The int8 quantiser: per-input centred 11-bit input grids, per-output-channel weight scales
//! `u[o] = max_i |W'[o,i]| / 127` (`W'` with the input scales folded in), per-channel 11-bit activation
//! scales chosen from the calibration box so that no activation can saturate inside it, integer biases,
//! and the rigorous logit error bound described in `FORMAT.md`.

use crate::format::{
    finish_frame, ModelError, ModelKind, Writer, HEADER_LEN, HIDDEN_SHIFT, INT8_GROUP,
    INT8_GROUP_LEN, INT8_OUTPUT_LEN, LANE_LIMIT, MAX_INPUTS, MAX_LAYERS, MAX_MEMBERS, MAX_NAME_LEN,
    MAX_SCRATCH, MAX_STATE_DIM, MAX_WIDTH, TRAILER_LEN,
};
use crate::model::Activation;

// ------------------------------------------------------------------------------------------------
// Runtime kernels
// ------------------------------------------------------------------------------------------------

/// Quantises one network input: `t = s·a + b` in f32, `q = clamp(trunc(t), 0, 2047) − 1024` (the
/// encoder puts `+1024.5` into `b`, so this is round-half-up of `(u − centre)/step`). The result lies in
/// `ACT_MIN ..= ACT_MAX`; NaN or infinite products saturate (states are checked to be finite first).
#[inline(always)]
pub fn quantise_input(s: f32, a: f32, b: f32) -> i16 {
    // `as` saturates (and maps NaN to 0), so this is total.
    ((s * a + b) as i32).clamp(0, 2047) as i16 - 1024
}

/// The two int8 weights `(w₀, w₁)` of a weight word `W = w₀ + w₁·2^24` (`w₀ ∈ [−2^23, 2^23)`).
#[inline(always)]
pub fn split_word(w: i32) -> (i32, i32) {
    let w0 = (w << 8) >> 8;
    (w0, (w >> 24) - (w0 >> 31))
}

/// `⌊(a·m + 2^31) / 2^32⌋`: the high word of the 64-bit product, rounded half up (Cortex-M4: `smmulr`).
#[inline(always)]
pub fn mul_hi_round(a: i32, m: i32) -> i32 {
    #[cfg(not(all(target_arch = "arm", not(target_has_atomic = "32"))))]
    {
        ((i64::from(a) * i64::from(m) + (1 << 31)) >> 32) as i32
    }
    // ARMv6-M (no 32×32→64 multiply): four 16×16 products, exact.
    #[cfg(all(target_arch = "arm", not(target_has_atomic = "32")))]
    {
        mul_hi_round_16x16(a, m)
    }
}

/// [`mul_hi_round`] from 16×16-bit products (what an ARMv6-M core can multiply in one instruction).
#[inline(always)]
pub fn mul_hi_round_16x16(a: i32, m: i32) -> i32 {
    let (ah, al) = (a >> 16, (a & 0xFFFF) as u32);
    let (mh, ml) = (m >> 16, (m & 0xFFFF) as u32);
    let ll = al * ml; // < 2^32
    let lh = ah.wrapping_mul(ml as i32); // |.| < 2^31
    let hl = (al as i32).wrapping_mul(mh); // |.| < 2^31
                                           // a·m + 2^31 = ah·mh·2^32 + (lh + hl + 2^15)·2^16 + ll; carry the low parts of the middle terms
                                           // first (the floors nest exactly).
    let mid = (ll >> 16) as i32 + (lh & 0xFFFF) + (hl & 0xFFFF) + (1 << 15); // < 4·2^16
    ah.wrapping_mul(mh)
        .wrapping_add(lh >> 16)
        .wrapping_add(hl >> 16)
        .wrapping_add(mid >> 16)
}

/// Fixed-point requantisation of an accumulator to an activation: `t = ⌊(acc·m + 2^31) / 2^32⌋`
/// (round-half-up of `acc · m · 2^-32`); for `t < 0` the LeakyReLU slope is applied to the rounded
/// value, `t' = ⌊(2t·sigma + 2^31) / 2^32⌋` (round-half-up of `t · sigma · 2^-31`, `sigma ≈ slope·2^31`);
/// the result is clamped to `ACT_MIN ..= ACT_MAX`.
///
/// `m ≥ 0` and `|acc| < 2^23` are checked at load, so nothing overflows (`|t| < 2^22`).
///
/// ReLU needs no case of its own: with `sigma = 0` a negative `t` gives `⌊2^31 / 2^32⌋ = 0`; Identity
/// (`sigma = 2^31 − 1`) gives `t' = t` for every `|t| ≤ 2^29`.
#[inline(always)]
pub fn requantise(acc: i32, m: i32, sigma: i32) -> i16 {
    let t = mul_hi_round(acc, m);
    // `m ≥ 0`: `acc < 0` gives `t ≤ 0`, and `t = 0` maps to 0 either way, so testing `acc` is testing `t`.
    let y = if acc < 0 {
        mul_hi_round(t.wrapping_shl(1), sigma)
    } else {
        t
    };
    y.clamp(crate::format::ACT_MIN, crate::format::ACT_MAX) as i16
}

#[inline(always)]
fn i32_le<const N: usize>(b: &[u8; N], at: usize) -> i32 {
    match b.get(at..at + 4) {
        Some(&[a, b, c, d]) => i32::from_le_bytes([a, b, c, d]),
        _ => 0,
    }
}

/// The initial accumulator of channel pair `p` of a group record: `(b₀ + 2^23) + b₁·2^24` (i64 LE).
#[inline(always)]
fn pair_init(r: &[u8; 32], p: usize) -> i64 {
    i64::from(i32_le(r, 8 * p) as u32) | (i64::from(i32_le(r, 8 * p + 4)) << 32)
}

/// The two accumulators `(A₀, A₁)` packed in a 64-bit pair accumulator `(A₀ + 2^23) + A₁·2^24`.
#[inline(always)]
fn lanes(acc: i64) -> (i32, i32) {
    (((acc as i32) & 0xFF_FFFF) - (1 << 23), (acc >> 24) as i32)
}

/// The four accumulators of one channel group over the inputs `x` (two at a time); `w` holds per pair of
/// inputs the words `[W₀₁(i), W₂₃(i), W₀₁(i+1), W₂₃(i+1)]`.
#[cfg(not(all(target_arch = "arm", not(target_has_atomic = "32"))))]
#[inline(always)]
fn dot_group(w: &[[u8; 16]], r: &[u8; 32], x: &[[i16; 2]]) -> [i32; 4] {
    // One 32×32→64 multiply-accumulate is two exact int8 MACs: |lane| < 2^23 is checked at load.
    let (mut a, mut b) = (pair_init(r, 0), pair_init(r, 1));
    for (&[x0, x1], w) in x.iter().zip(w) {
        let (x0, x1) = (i64::from(x0), i64::from(x1));
        a = a.wrapping_add(i64::from(i32_le(w, 0)) * x0);
        b = b.wrapping_add(i64::from(i32_le(w, 4)) * x0);
        a = a.wrapping_add(i64::from(i32_le(w, 8)) * x1);
        b = b.wrapping_add(i64::from(i32_le(w, 12)) * x1);
    }
    let (a, b) = (lanes(a), lanes(b));
    [a.0, a.1, b.0, b.1]
}

/// ARMv6-M: the same sums with 32-bit multiplies, reading each int8 weight as a byte of its word.
#[cfg(all(target_arch = "arm", not(target_has_atomic = "32")))]
#[inline(always)]
fn dot_group(w: &[[u8; 16]], r: &[u8; 32], x: &[[i16; 2]]) -> [i32; 4] {
    dot_group_bytes(w, r, x)
}

/// [`dot_group`] with 32-bit arithmetic: `w₀` is byte 0 of a word, `w₁` byte 3 plus the borrow of `w₀`.
#[inline(always)]
#[allow(dead_code)]
fn dot_group_bytes(w: &[[u8; 16]], r: &[u8; 32], x: &[[i16; 2]]) -> [i32; 4] {
    let ((mut a0, mut a1), (mut b0, mut b1)) = (lanes(pair_init(r, 0)), lanes(pair_init(r, 1)));
    let split = |w: &[u8; 16], k: usize| {
        let w0 = i32::from(w[k] as i8);
        (w0, i32::from(w[k + 3] as i8) - (w0 >> 31))
    };
    for (&[x0, x1], w) in x.iter().zip(w) {
        for (x, k) in [(i32::from(x0), 0), (i32::from(x1), 8)] {
            let ((p0, p1), (q0, q1)) = (split(w, k), split(w, k + 4));
            a0 = a0.wrapping_add(p0 * x);
            a1 = a1.wrapping_add(p1 * x);
            b0 = b0.wrapping_add(q0 * x);
            b1 = b1.wrapping_add(q1 * x);
        }
    }
    [a0, a1, b0, b1]
}

/// One int8 hidden layer: `y[o] = requantise(b[o] + Σ_i w[o,i]·x[i])`, four channels (two 64-bit pair
/// accumulators) per pass over the inputs, two inputs per step.
///
/// `weights` holds, per group of four channels and per pair of inputs `(i, i+1)`, the four little-endian
/// words `W₀₁(i), W₂₃(i), W₀₁(i+1), W₂₃(i+1)` with `W_cd(i) = w[c,i] + w[d,i]·2^24` (an odd `in_dim` is
/// padded with a zero weight); `groups` one 32-byte record per group (two initial pair accumulators,
/// four multipliers); `x` the inputs in pairs, `⌈in_dim/2⌉` of them (the padding input's weights are
/// zero). `y` receives the outputs, four per group (the padding channels are empty).
///
/// Total: every length is taken from the slices themselves (`zip`), so there is no failure to signal.
#[inline(always)]
pub(crate) fn hidden_layer_i8(
    weights: &[u8],
    groups: &[u8],
    sigma: i32,
    x: &[[i16; 2]],
    y: &mut [[i16; 4]],
) {
    let (words, _) = weights.as_chunks::<16>();
    let (records, _) = groups.as_chunks::<32>();
    // `x` is never empty (in_dim ≥ 1); `max(1)` only spares `chunks_exact` its panic.
    let per_group = words.chunks_exact(x.len().max(1));
    for ((out, r), w) in y.iter_mut().zip(records).zip(per_group) {
        let [a0, a1, b0, b1] = dot_group(w, r, x);
        out[0] = requantise(a0, i32_le(r, 16), sigma);
        out[1] = requantise(a1, i32_le(r, 20), sigma);
        out[2] = requantise(b0, i32_le(r, 24), sigma);
        out[3] = requantise(b1, i32_le(r, 28), sigma);
    }
}

/// The int8 output layer (one channel): its accumulator `b + Σ_i w[i]·x[i]` (i8 weights, i32 bias),
/// compared with the integer threshold by the caller. `x` has at least `weights.len()` entries
/// (further entries are not read). Total: no failure value exists.
#[inline(always)]
pub(crate) fn output_i8(weights: &[u8], bias: i32, x: &[i16]) -> i32 {
    let mut a = bias;
    for (&x, &w) in x.iter().zip(weights) {
        a = a.wrapping_add(i32::from(w as i8) * i32::from(x));
    }
    a
}

// ------------------------------------------------------------------------------------------------
// Float model description
// ------------------------------------------------------------------------------------------------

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

    fn bias(&self, o: usize) -> f32 {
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

/// How the verdict in a file was made conservative (format v4).
///
/// The trainer's conservative verdict is an ensemble of `members` independently trained classifiers, each
/// with a threshold calibrated on held-out demonstration states, distilled into the one network the file
/// holds; this record is what the trainer measured. It describes the file and changes no verdict.
///
/// Valid records ([`is_valid`](Self::is_valid); the encoder and the loader reject others): `members ≤`
/// [`MAX_MEMBERS`]; `members = 0` (a plain model) with all three fractions NaN; `calibration` in
/// `(0, 1]` or NaN; `held_out_feasible` and `spread` in `[0, 1]` or NaN. NaN means unknown (note that a
/// record holding NaN does not compare equal to itself with `==`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VerdictInfo {
    /// Ensemble members the exported network was distilled from (0: a plain, single model).
    pub members: u16,
    /// Fraction of held-out demonstration states each member was calibrated to keep feasible (NaN: unknown).
    pub calibration: f32,
    /// Fraction of held-out demonstration states the distilled verdict calls feasible (NaN: unknown).
    pub held_out_feasible: f32,
    /// Fraction of sampled states of the calibrated box where the members disagree (NaN: unknown).
    pub spread: f32,
}

impl VerdictInfo {
    /// A plain model: no ensemble (`members = 0`), every fraction NaN.
    pub const PLAIN: VerdictInfo = VerdictInfo {
        members: 0,
        calibration: f32::NAN,
        held_out_feasible: f32::NAN,
        spread: f32::NAN,
    };

    /// Whether the format admits this record (see [`VerdictInfo`]).
    pub fn is_valid(&self) -> bool {
        let ratio = |x: f32| x.is_nan() || (0.0..=1.0).contains(&x);
        let calibration =
            self.calibration.is_nan() || (self.calibration > 0.0 && self.calibration <= 1.0);
        let plain_is_empty = self.members != 0
            || (self.calibration.is_nan()
                && self.held_out_feasible.is_nan()
                && self.spread.is_nan());
        self.members <= MAX_MEMBERS
            && plain_is_empty
            && calibration
            && ratio(self.held_out_feasible)
            && ratio(self.spread)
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

    fn validate(&self, state_dim: usize) -> Result<(), ModelError> {
        let ratio = |x: f32| x.is_nan() || (0.0..=1.0).contains(&x);
        if self.env.len() > MAX_NAME_LEN || self.state_names.iter().any(|n| n.len() > MAX_NAME_LEN)
        {
            return Err(ModelError::LimitsExceeded);
        }
        if !(self.state_names.is_empty() || self.state_names.len() == state_dim)
            || !ratio(self.float_iou)
            || !ratio(self.quant_iou)
            || !ratio(self.agreement)
            || !self.verdict.is_valid()
        {
            return Err(ModelError::InvalidSpec);
        }
        Ok(())
    }
}

/// A buffer size that is always sufficient for [`encode_f32`] or [`encode_int8`] of `spec` with `meta`.
pub fn encoded_len_bound(spec: &FloatModelSpec<'_>, meta: &Metadata<'_>) -> usize {
    let n_in = spec.inputs.len();
    let mut n = HEADER_LEN + TRAILER_LEN + 64 + 3 * 5 + n_in * (1 + 24);
    for l in spec.layers {
        let g = l.out_dim.div_ceil(INT8_GROUP);
        n += 32
            + (l.in_dim * l.out_dim * 4).max(g * (l.in_dim + 1) * 8)
            + (g * INT8_GROUP_LEN).max(4 * l.out_dim);
    }
    // env, state name count, seed, three ratios, the verdict record (members varint, three f32).
    n += 5 + meta.env.len() + 5 + 10 + 12 + 3 + 12;
    n + meta.state_names.iter().map(|s| s.len() + 5).sum::<usize>()
}

// ------------------------------------------------------------------------------------------------
// Encoding
// ------------------------------------------------------------------------------------------------

fn put_f32s(w: &mut Writer<'_>, n: usize, f: impl Fn(usize) -> f32) -> Result<(), ModelError> {
    w.put_bytes_with(n * 4, |region| {
        for (k, c) in region.chunks_exact_mut(4).enumerate() {
            c.copy_from_slice(&f(k).to_le_bytes());
        }
        Ok(())
    })
}

fn put_head(
    w: &mut Writer<'_>,
    kind: ModelKind,
    spec: &FloatModelSpec<'_>,
    range: &[(f32, f32)],
    input_quant: &[(f32, f32)],
    logit_scale: f32,
) -> Result<(), ModelError> {
    let n_in = spec.inputs.len();
    w.put(&kind.tag())?;
    w.put(&(spec.state_dim as u32))?;
    w.put_bytes_with(n_in, |r| {
        for (b, &i) in r.iter_mut().zip(spec.inputs) {
            *b = i as u8;
        }
        Ok(())
    })?;
    let pairs = |v: &[(f32, f32)], k: usize| {
        if k.is_multiple_of(2) {
            v[k / 2].0
        } else {
            v[k / 2].1
        }
    };
    put_f32s(w, 2 * n_in, |k| {
        if k % 2 == 0 {
            spec.mean[k / 2]
        } else {
            spec.scale[k / 2]
        }
    })?;
    put_f32s(w, 2 * n_in, |k| pairs(range, k))?;
    put_f32s(w, 2 * input_quant.len(), |k| pairs(input_quant, k))?;
    w.put(&logit_scale)?;
    w.put(&(spec.layers.len() as u32))
}

fn put_tail(
    w: &mut Writer<'_>,
    spec: &FloatModelSpec<'_>,
    threshold_int: i32,
    bound: f32,
    meta: &Metadata<'_>,
) -> Result<(), ModelError> {
    w.put(&spec.threshold)?;
    w.put(&threshold_int)?;
    w.put(&bound)?;
    w.put(meta.env)?;
    w.put(&(meta.state_names.len() as u32))?;
    for n in meta.state_names {
        w.put(*n)?;
    }
    w.put(&meta.seed)?;
    w.put(&meta.float_iou)?;
    w.put(&meta.quant_iou)?;
    w.put(&meta.agreement)?;
    let v = &meta.verdict;
    w.put(&v.members)?;
    w.put(&v.calibration)?;
    w.put(&v.held_out_feasible)?;
    w.put(&v.spread)
}

/// Writes `spec` as an f32 `.pucl` model into `out`; returns the number of bytes written.
///
/// The f32 model stores the weights exactly, with input ranges `(-∞, ∞)`.
pub fn encode_f32(
    spec: &FloatModelSpec<'_>,
    meta: &Metadata<'_>,
    out: &mut [u8],
) -> Result<usize, ModelError> {
    spec.validate()?;
    meta.validate(spec.state_dim)?;
    let range = [(f32::NEG_INFINITY, f32::INFINITY); MAX_INPUTS];
    let mut w = Writer::new(out, HEADER_LEN);
    put_head(
        &mut w,
        ModelKind::F32,
        spec,
        &range[..spec.inputs.len()],
        &[],
        0.0,
    )?;
    for l in spec.layers {
        w.put(&(l.out_dim as u32))?;
        w.put(&l.activation)?;
        put_f32s(&mut w, l.in_dim * l.out_dim, |k| {
            l.weight(k / l.in_dim, k % l.in_dim)
        })?;
        put_f32s(&mut w, l.out_dim, |o| l.bias(o))?;
        w.put(&0u8)?;
    }
    put_tail(&mut w, spec, 0, 0.0, meta)?;
    let body_len = w.pos() - HEADER_LEN;
    finish_frame(out, body_len)
}

/// The smallest f32 `≥ x` (for non-negative finite `x`).
fn f32_up(x: f64) -> f32 {
    let f = x as f32;
    if (f as f64) < x {
        libm::nextafterf(f, f32::INFINITY)
    } else {
        f
    }
}

/// Relative rounding bound of an f32 dot product of length `n` plus bias (`(n + 2) · 2^-24`, padded).
fn gamma(n: usize) -> f64 {
    1.01 * (n as f64 + 2.0) * libm::ldexp(1.0, -24)
}

/// Number of sub-boxes the calibrated box is split into for interval propagation (per input:
/// `⌊SUB_BOXES^(1/n_in)⌋` slices, at least 1).
const SUB_BOXES: f64 = 4096.0;

/// Largest quantised activation magnitude the quantiser lets a value reach inside the calibrated box
/// (one step of headroom below `ACT_MAX`, so that rounding never clamps there).
const Q_TARGET: f64 = 1022.0;

/// Largest requantisation multiplier `M` (`M · 2^32` must stay below `2^31`).
const M_MAX: f64 = 0.24;

/// Union over a grid of sub-boxes of the normalised input box of the interval of every pre-activation
/// of the exact float MLP. Splitting the box makes interval arithmetic much tighter than propagating
/// the whole box at once, while still containing every reachable value.
fn pre_activation_ranges(
    spec: &FloatModelSpec<'_>,
    lo: &[f64; MAX_WIDTH],
    hi: &[f64; MAX_WIDTH],
    pre: &mut [[(f64, f64); MAX_WIDTH]; MAX_LAYERS],
) {
    let n_in = spec.inputs.len();
    let per_dim = (libm::floor(libm::pow(SUB_BOXES, 1.0 / n_in as f64) + 1e-9) as usize).max(1);
    let mut counter = [0usize; MAX_INPUTS];
    loop {
        let mut a_lo = [0f64; MAX_WIDTH];
        let mut a_hi = [0f64; MAX_WIDTH];
        for j in 0..n_in {
            let width = (hi[j] - lo[j]) / per_dim as f64;
            a_lo[j] = lo[j] + width * counter[j] as f64;
            a_hi[j] = if counter[j] + 1 == per_dim {
                hi[j]
            } else {
                lo[j] + width * (counter[j] + 1) as f64
            };
        }
        for (k, l) in spec.layers.iter().enumerate() {
            let mut z_lo = [0f64; MAX_WIDTH];
            let mut z_hi = [0f64; MAX_WIDTH];
            for o in 0..l.out_dim {
                let (mut zl, mut zh) = (l.bias(o) as f64, l.bias(o) as f64);
                for i in 0..l.in_dim {
                    let wf = l.weight(o, i) as f64;
                    let (p, q) = (wf * a_lo[i], wf * a_hi[i]);
                    zl += p.min(q);
                    zh += p.max(q);
                }
                z_lo[o] = zl;
                z_hi[o] = zh;
                pre[k][o].0 = pre[k][o].0.min(zl);
                pre[k][o].1 = pre[k][o].1.max(zh);
            }
            let slope = l.activation.negative_slope() as f64;
            let act = |z: f64| if z >= 0.0 { z } else { z * slope };
            for o in 0..l.out_dim {
                a_lo[o] = act(z_lo[o]);
                a_hi[o] = act(z_hi[o]);
            }
        }
        // Next sub-box (mixed-radix counter).
        let mut j = 0;
        loop {
            if j == n_in {
                return;
            }
            counter[j] += 1;
            if counter[j] < per_dim {
                break;
            }
            counter[j] = 0;
            j += 1;
        }
    }
}

/// What the quantiser knows about each input of a layer (the int8 path's integer activations).
#[derive(Clone, Copy)]
struct Inputs {
    /// The real value an integer input `q` stands for is `off + scale · q`.
    off: [f64; MAX_WIDTH],
    scale: [f64; MAX_WIDTH],
    /// Bound on `|q|` for states in the calibrated box.
    q_abs: [f64; MAX_WIDTH],
    /// Interval of the exact float activation over the box.
    lo: [f64; MAX_WIDTH],
    hi: [f64; MAX_WIDTH],
    /// Bound on |int8-path real value − exact float value|.
    e_int: [f64; MAX_WIDTH],
    /// Bound on |f32 reference value − exact float value|.
    e_f32: [f64; MAX_WIDTH],
}

const NO_INPUTS: Inputs = Inputs {
    off: [0.0; MAX_WIDTH],
    scale: [0.0; MAX_WIDTH],
    q_abs: [0.0; MAX_WIDTH],
    lo: [0.0; MAX_WIDTH],
    hi: [0.0; MAX_WIDTH],
    e_int: [0.0; MAX_WIDTH],
    e_f32: [0.0; MAX_WIDTH],
};

// ------------------------------------------------------------------------------------------------
// Derived quantities the loader recomputes (shared by the encoder and the loader, so that both compute
// the same bits in the same precision; see FORMAT.md "Exact validation")
// ------------------------------------------------------------------------------------------------

/// `λ = ln(d / (1 − d))` in f64: `d` widened to f64, one f64 division, the `libm` crate's `log`
/// (a pure-software port of musl's; the same bits on every target). The int8 threshold is defined with it.
pub fn logit_f64(d: f32) -> f64 {
    let d = d as f64;
    libm::log(d / (1.0 - d))
}

/// An int8 model's logit scale `ℓ` is admissible: finite, `> 0`, and `ℓ · 2^23` finite in f32 (so that
/// [`logit`](crate::ConstraintModel::logit) `= A·ℓ` is finite for every accumulator `|A| < 2^23`).
pub fn logit_scale_ok(ls: f32) -> bool {
    ls.is_finite() && ls > 0.0 && (ls * LANE_LIMIT as f32).is_finite()
}

/// The integer threshold `T` of an int8 model with threshold `d ∈ (0, 1)` and logit scale `ℓ`: the
/// smallest integer `t` with `t·ℓ > λ` (`λ` = [`logit_f64`]`(d)`, products exact in f64), clamped to
/// `[−2^23, 2^23]`. Since every accumulator satisfies `|A| < 2^23`, `A ≥ T ⇔ A·ℓ > λ` exactly (the
/// clamp changes no verdict). `None` when `d` or `ℓ` is not admissible.
pub fn threshold_int_of(d: f32, ls: f32) -> Option<i32> {
    if !(d > 0.0 && d < 1.0 && logit_scale_ok(ls)) {
        return None;
    }
    let (l, s) = (logit_f64(d), ls as f64);
    if !l.is_finite() {
        return None;
    }
    let lim = LANE_LIMIT as f64;
    // `l / s` is finite (|l| < 20, s ≥ 2^-149) and within 1 of the exact quotient where it matters;
    // the steps below make `t` exact. For |t| ≤ 2^23 + 8, `t·s` (24-bit × 24-bit) is exact in f64.
    let mut t = (libm::floor(l / s) + 1.0).clamp(-lim - 2.0, lim + 2.0);
    for _ in 0..4 {
        if (t - 1.0) * s > l {
            t -= 1.0;
        } else if t * s <= l {
            t += 1.0;
        }
    }
    Some(t.clamp(-lim, lim) as i32)
}

/// The quantisation map of one network input, derived from its normalisation and calibrated range.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct InputMap {
    /// The calibrated interval in normalised units, `lo ≤ hi`.
    pub lo: f64,
    pub hi: f64,
    /// Its centre and the quantisation step `Δ = half-width / 1022` (`1/1022` for an empty interval).
    pub centre: f64,
    pub step: f64,
    /// The runtime's affine map `t = s·a + b`.
    pub a: f32,
    pub b: f32,
}

/// Computes an input's quantisation map from `mean`, `scale` and its calibrated range `[r_lo, r_hi]`
/// (state units) exactly as FORMAT.md specifies; the loader recomputes it and requires equality with
/// the stored `(a, b)`. Errors: `InvalidCalibration` (the normalised range is not finite),
/// `LimitsExceeded` (`a` or `b` not finite, `a = 0`, or the step `scale / a` not finite in f32).
pub(crate) fn input_map(
    mean: f32,
    scale: f32,
    r_lo: f32,
    r_hi: f32,
) -> Result<InputMap, ModelError> {
    let u0 = ((r_lo - mean) * scale) as f64;
    let u1 = ((r_hi - mean) * scale) as f64;
    if !u0.is_finite() || !u1.is_finite() {
        return Err(ModelError::InvalidCalibration);
    }
    let (lo, hi) = (u0.min(u1), u0.max(u1));
    let centre = 0.5 * (lo + hi);
    let half = 0.5 * (hi - lo);
    let step = if half > 0.0 {
        half / Q_TARGET
    } else {
        1.0 / Q_TARGET
    };
    let a = (scale as f64 / step) as f32;
    let b = ((-(mean as f64) * scale as f64 - centre) / step + 1024.5) as f32;
    if !(a.is_finite() && b.is_finite() && a != 0.0 && (scale / a).is_finite()) {
        return Err(ModelError::LimitsExceeded);
    }
    Ok(InputMap {
        lo,
        hi,
        centre,
        step,
        a,
        b,
    })
}

/// `slope · 2^31`, rounded, at most `2^31 − 1` (what the loader computes from the stored f32 slope).
pub(crate) fn sigma_of(slope: f32) -> i32 {
    // slope is an f32 in [0, 1]; `as` saturates slope = 1 to 2^31 − 1 (and maps NaN to 0).
    libm::round(slope as f64 * 2147483648.0) as i32
}

/// Writes `spec` as an int8 `.pucl` model into `out`; returns the number of bytes written.
///
/// `calibration` yields full states (length `spec.state_dim`, finite). Their per-input minimum and
/// maximum form the calibrated box that is stored in the file; the input and activation scales are
/// chosen so that nothing can saturate inside that box, and the stored logit error bound holds for every
/// state in it. Use states that cover the region where the model will be queried (e.g. the IoU grid).
pub fn encode_int8<S: AsRef<[f32]>>(
    spec: &FloatModelSpec<'_>,
    calibration: impl IntoIterator<Item = S>,
    meta: &Metadata<'_>,
    out: &mut [u8],
) -> Result<usize, ModelError> {
    spec.validate()?;
    meta.validate(spec.state_dim)?;
    let n_in = spec.inputs.len();
    let n_layers = spec.layers.len();
    let round8 = |n: usize| n.next_multiple_of(INT8_GROUP);
    if round8(n_in) > MAX_SCRATCH
        || spec.layers[..n_layers - 1]
            .iter()
            .any(|l| round8(l.in_dim) + round8(l.out_dim) > MAX_SCRATCH)
    {
        return Err(ModelError::LimitsExceeded);
    }

    // Calibrated box, in state units.
    let mut range = [(f32::INFINITY, f32::NEG_INFINITY); MAX_INPUTS];
    let mut seen = false;
    for s in calibration {
        let s = s.as_ref();
        if s.len() != spec.state_dim || s.iter().any(|v| !v.is_finite()) {
            return Err(ModelError::InvalidCalibration);
        }
        for (r, &i) in range.iter_mut().zip(spec.inputs) {
            r.0 = r.0.min(s[i]);
            r.1 = r.1.max(s[i]);
        }
        seen = true;
    }
    if !seen {
        return Err(ModelError::InvalidCalibration);
    }

    // Per input: the normalised interval (computed as the f32 path does), its centre and step, and the
    // runtime's affine map t = s·a + b, q = trunc(t) − 1024 = round((u − centre) / step).
    let mut x = NO_INPUTS;
    let mut quant_ab = [(0f32, 0f32); MAX_INPUTS];
    for (j, r) in range.iter().enumerate().take(n_in) {
        let (mean, scale) = (spec.mean[j], spec.scale[j]);
        let InputMap {
            lo,
            hi,
            centre,
            step,
            a,
            b,
        } = input_map(mean, scale, r.0, r.1)?;
        quant_ab[j] = (a, b);
        // Rounding of a, b to f32 and of the two f32 operations, in steps (|t| ≤ 2048 in the box).
        let s_abs = (r.0.abs().max(r.1.abs())) as f64;
        let eps = 1.01
            * libm::ldexp(1.0, -24)
            * (2.0 * s_abs * (a as f64).abs() + (b as f64).abs() + 2100.0);
        x.off[j] = centre;
        x.scale[j] = step;
        x.q_abs[j] = (Q_TARGET + 0.5 + eps).min(1024.0);
        x.lo[j] = lo;
        x.hi[j] = hi;
        x.e_int[j] = step * (0.5 + eps);
        x.e_f32[j] = 1.01 * libm::ldexp(1.0, -23) * lo.abs().max(hi.abs());
    }

    let mut pre = [[(f64::INFINITY, f64::NEG_INFINITY); MAX_WIDTH]; MAX_LAYERS];
    pre_activation_ranges(spec, &x.lo, &x.hi, &mut pre);

    // The head holds the logit scale, known only after the last layer: write it with a placeholder
    // now (its length does not depend on the value) and again at the end.
    let mut w = Writer::new(out, HEADER_LEN);
    put_head(
        &mut w,
        ModelKind::Int8,
        spec,
        &range[..n_in],
        &quant_ab[..n_in],
        1.0,
    )?;

    let mut bound = 0.0f64;
    let mut threshold_int = 0i32;
    let mut logit_scale = 0.0f32;
    for (k, l) in spec.layers.iter().enumerate() {
        let last = k + 1 == n_layers;
        let (n, m) = (l.in_dim, l.out_dim);
        // Real weight on integer input i, and the bias with the inputs' offsets folded in.
        let wq = |o: usize, i: usize| l.weight(o, i) as f64 * x.scale[i];
        let bias_of = |o: usize| {
            l.bias(o) as f64
                + (0..n)
                    .map(|i| l.weight(o, i) as f64 * x.off[i])
                    .sum::<f64>()
        };
        let mut u = [0f64; MAX_WIDTH];
        let mut q_b = [0i32; MAX_WIDTH];
        let mut dz = [0f64; MAX_WIDTH];
        let mut f32_err = [0f64; MAX_WIDTH];
        let mut z_lo = [0f64; MAX_WIDTH];
        let mut z_hi = [0f64; MAX_WIDTH];
        for o in 0..m {
            let row_max = (0..n).map(|i| wq(o, i).abs()).fold(0.0, f64::max);
            let bias = bias_of(o);
            let mut s = if row_max > 0.0 {
                row_max / 127.0
            } else if bias != 0.0 {
                bias.abs() / (0.5 * LANE_LIMIT as f64)
            } else {
                1.0
            };
            // Every accumulator must stay inside ±2^23 for any inputs in [−1024, 1023].
            let mut tries = 0;
            let qb = loop {
                if last {
                    // The logit scale is stored as f32: make it exact.
                    s = f32_up(s) as f64;
                }
                let qb = libm::round(bias / s);
                let sum: f64 = (0..n)
                    .map(|i| libm::round(wq(o, i) / s).clamp(-127.0, 127.0).abs())
                    .sum();
                if qb.abs() + 1024.0 * sum < LANE_LIMIT as f64 {
                    break qb;
                }
                s *= 1.0625;
                tries += 1;
                if tries > 400 {
                    return Err(ModelError::LimitsExceeded);
                }
            };
            if !(s.is_finite() && s > 0.0) {
                return Err(ModelError::LimitsExceeded);
            }
            u[o] = s;
            q_b[o] = qb as i32;
            let (mut zlo, mut zhi) = (l.bias(o) as f64, l.bias(o) as f64);
            let mut d = (qb * s - bias).abs();
            let mut mag = (l.bias(o) as f64).abs();
            let mut ef = 0.0;
            for i in 0..n {
                let wf = l.weight(o, i) as f64;
                let qw = libm::round(wq(o, i) / s).clamp(-127.0, 127.0);
                d += (qw * s - wq(o, i)).abs() * x.q_abs[i] + wf.abs() * x.e_int[i];
                let (p, q) = (wf * x.lo[i], wf * x.hi[i]);
                zlo += p.min(q);
                zhi += p.max(q);
                mag += wf.abs() * (x.lo[i].abs().max(x.hi[i].abs()) + x.e_f32[i]);
                ef += wf.abs() * x.e_f32[i];
            }
            dz[o] = d;
            // f32 reference: propagated error plus the rounding of this dot product (and of the slope).
            f32_err[o] = ef + gamma(n) * mag + libm::ldexp(1.0, -23) * mag;
            // Both the whole-box interval and the union over sub-boxes contain the true range.
            z_lo[o] = zlo.max(pre[k][o].0);
            z_hi[o] = zhi.min(pre[k][o].1);
        }
        // Layer record: out_dim, activation, weights, pair records, shift.
        w.put(&(m as u32))?;
        w.put(&l.activation)?;
        let qw = |o: usize, i: usize| -> i32 {
            if o < m {
                libm::round(wq(o, i) / u[o]).clamp(-127.0, 127.0) as i32
            } else {
                0
            }
        };
        let groups = m.div_ceil(INT8_GROUP);
        if last {
            // Output layer: i8 weights and an i32 bias.
            w.put_bytes_with(n, |region| {
                for (i, byte) in region.iter_mut().enumerate() {
                    *byte = qw(0, i) as i8 as u8;
                }
                Ok(())
            })?;
            w.put_bytes_with(INT8_OUTPUT_LEN, |r| {
                r.copy_from_slice(&q_b[0].to_le_bytes());
                Ok(())
            })?;
        } else {
            // Per group of four channels and per pair of inputs (i, i+1): W01(i), W23(i), W01(i+1),
            // W23(i+1), with Wcd(i) = w[c,i] + w[d,i]·2^24; an odd in_dim gets a zero input.
            let n2 = n.next_multiple_of(2);
            w.put_bytes_with(groups * n2 * 8, |region| {
                for (kk, word) in region.chunks_exact_mut(4).enumerate() {
                    let (g, j, k) = (kk / (4 * n2 / 2), (kk / 4) % (n2 / 2), kk % 4);
                    let (i, c) = (2 * j + k / 2, INT8_GROUP * g + 2 * (k % 2));
                    let v = if i < n {
                        qw(c, i).wrapping_add(qw(c + 1, i).wrapping_shl(24))
                    } else {
                        0
                    };
                    word.copy_from_slice(&v.to_le_bytes());
                }
                Ok(())
            })?;
        }
        let put_groups = |w: &mut Writer<'_>, mults: &[i32; MAX_WIDTH]| {
            w.put_bytes_with(groups * INT8_GROUP_LEN, |region| {
                for (g, rec) in region.chunks_exact_mut(INT8_GROUP_LEN).enumerate() {
                    let bias = |c: usize| i64::from(if c < m { q_b[c] } else { 0 });
                    let mult = |c: usize| if c < m { mults[c] } else { 0 };
                    for p in 0..2 {
                        let c = INT8_GROUP * g + 2 * p;
                        let init = (bias(c) + (1 << 23)) + (bias(c + 1) << 24);
                        rec[8 * p..8 * p + 8].copy_from_slice(&init.to_le_bytes());
                    }
                    for k in 0..INT8_GROUP {
                        let c = INT8_GROUP * g + k;
                        rec[16 + 4 * k..20 + 4 * k].copy_from_slice(&mult(c).to_le_bytes());
                    }
                }
                Ok(())
            })
        };
        if last {
            w.put(&0u8)?;
            let ls = u[0];
            logit_scale = ls as f32;
            if !logit_scale_ok(logit_scale) {
                return Err(ModelError::LimitsExceeded);
            }
            let ls = logit_scale as f64;
            let ld = logit_f64(spec.threshold);
            // acc ≥ T  ⇔  acc · ls > logit(d), exactly (see `threshold_int_of`); the loader recomputes it.
            threshold_int =
                threshold_int_of(spec.threshold, logit_scale).ok_or(ModelError::LimitsExceeded)?;
            // The accumulator times the f32 logit scale is the int8 logit; its unit differs from u[0]
            // by the f32 rounding, which scales the whole logit (relative 2^-24).
            let max_logit = z_lo[0].abs().max(z_hi[0].abs()) + dz[0];
            // The threshold compare is exact in the integer domain; the f32 reference computes logit(d)
            // in f32 (a few ulp).
            bound = dz[0]
                + f32_err[0]
                + max_logit * ((ls - u[0]).abs() / u[0])
                + 1e-6 * (1.0 + ld.abs());
            break;
        }
        // Output activation scales, per channel: φ(ẑ) stays within R_o over the box.
        let slope = l.activation.negative_slope() as f64;
        let act = |z: f64| if z >= 0.0 { z } else { z * slope };
        let mut reach = [0f64; MAX_WIDTH];
        for o in 0..m {
            reach[o] = act(z_lo[o] - dz[o]).abs().max(act(z_hi[o] + dz[o]).abs());
        }
        let r_max = reach[..m].iter().copied().fold(0.0, f64::max);
        let mut s_out = [0f64; MAX_WIDTH];
        let mut mult = [0f64; MAX_WIDTH];
        let mut m_max = 0.0f64;
        for o in 0..m {
            // Halfway between a per-channel scale (R_o) and a per-layer one (R_max): fine activation
            // steps for small channels without making the next layer's weights too uneven.
            let r = if reach[o] > 0.0 {
                libm::sqrt(reach[o] * r_max).max(r_max * 1e-3)
            } else if r_max > 0.0 {
                r_max
            } else {
                1.0
            };
            let so = (r / Q_TARGET).max(u[o] / M_MAX);
            s_out[o] = so;
            mult[o] = u[o] / so;
            m_max = m_max.max(mult[o]);
        }
        // Multipliers in units of 2^-32: m = round(M·2^32) < 2^31 since M ≤ M_MAX.
        if m_max * libm::ldexp(1.0, 32) >= 2147483647.0 {
            return Err(ModelError::LimitsExceeded);
        }
        let sigma = sigma_of(l.activation.negative_slope());
        let sig = sigma as f64 * libm::ldexp(1.0, -31);
        let unit = libm::ldexp(1.0, -32);
        let mut mults = [0i32; MAX_WIDTH];
        let mut next = NO_INPUTS;
        for o in 0..m {
            let mi = libm::round(mult[o] * libm::ldexp(1.0, 32)) as i32;
            mults[o] = mi;
            let m_pos = mi as f64 * unit;
            // Largest accumulator of either sign inside the box.
            let acc_pos = (z_hi[o] + dz[o]).max(0.0) / u[o];
            let acc_neg = (dz[o] - z_lo[o]).max(0.0) / u[o];
            // t = round(A·m̂) ∈ [−(acc_neg·m̂ + 1/2), acc_pos·m̂ + 1/2]; negative t become
            // round(t·sig), |.| ≤ sig·|t| + 1/2. Neither may reach the clamp.
            if acc_pos * m_pos + 0.5 > 1023.0
                || (sigma != 0 && sig * (acc_neg * m_pos + 0.5) + 0.5 > 1024.0)
            {
                return Err(ModelError::LimitsExceeded);
            }
            let mut mult_err = (m_pos - mult[o]).abs() * acc_pos;
            if sigma != 0 {
                // Negative side: the second rounding of t (its first rounding error, at most 1/2,
                // scaled by sig) and the multiplier error of sig·m̂ against slope·M.
                mult_err =
                    mult_err.max(0.5 * sig + (sig * m_pos - mult[o] * slope).abs() * acc_neg);
            }
            let e = dz[o] + s_out[o] * (0.5 + mult_err);
            let (lo, hi) = (act(z_lo[o]), act(z_hi[o]));
            next.off[o] = 0.0;
            next.scale[o] = s_out[o];
            next.lo[o] = lo;
            next.hi[o] = hi;
            next.e_int[o] = e;
            next.e_f32[o] = f32_err[o];
            next.q_abs[o] = ((lo.abs().max(hi.abs()) + e) / s_out[o]).min(1024.0);
        }
        put_groups(&mut w, &mults)?;
        w.put(&HIDDEN_SHIFT)?;
        x = next;
    }
    let bound = f32_up(bound * (1.0 + 1e-6));
    put_tail(&mut w, spec, threshold_int, bound, meta)?;
    let body_len = w.pos() - HEADER_LEN;
    // Now that the logit scale is known, rewrite the head (same length: only an f32 changes).
    let mut head = Writer::new(out, HEADER_LEN);
    put_head(
        &mut head,
        ModelKind::Int8,
        spec,
        &range[..n_in],
        &quant_ab[..n_in],
        logit_scale,
    )?;
    finish_frame(out, body_len)
}

#[cfg(test)]
mod tests {
    use super::*;

    extern crate std;
    use std::vec::Vec;

    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> i32 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (self.0 >> 32) as i32
        }
    }

    #[test]
    fn requantise_rounds_half_up_clamps_and_applies_the_slope() {
        // m · 2^-32 = 2^29 · 2^-32 = 1/8.
        let m = 1 << 29;
        assert_eq!(requantise(12, m, 0), 2); // 1.5 -> 2
        assert_eq!(requantise(20, m, 0), 3); // 2.5 -> 3
        assert_eq!(requantise(19, m, 0), 2); // 2.375 -> 2
        assert_eq!(requantise(-12, m, 0), 0); // ReLU
        assert_eq!(requantise(-3, m, 0), 0); // ReLU, t = 0
        assert_eq!(requantise(100_000, m, 0), 1023); // clamp
        let identity = sigma_of(1.0);
        assert_eq!(identity, i32::MAX);
        assert_eq!(requantise(-12, m, identity), -1); // -1.5 -> -1 (round half up)
        assert_eq!(requantise(-20, m, identity), -2); // -2.5 -> -2
        assert_eq!(requantise(-100_000, m, identity), -1024);
        // LeakyReLU 0.25: the slope is applied to the rounded t, rounding again.
        let quarter = sigma_of(0.25);
        assert_eq!(quarter, 1 << 29);
        assert_eq!(requantise(-48, m, quarter), -1); // t = -6 -> -1.5 -> -1
        assert_eq!(requantise(-56, m, quarter), -2); // t = -7 -> -1.75 -> -2
        assert_eq!(requantise(-2, m, quarter), 0); // t = 0
        assert_eq!(requantise(56, m, quarter), 7);
        assert_eq!(requantise(7, 0, 0), 0);
    }

    #[test]
    fn requantise_matches_exact_rational_rounding() {
        let mut g = Lcg(7);
        let round = |p: i64| (p + (1i64 << 31)) >> 32; // round half up of p · 2^-32
        for _ in 0..20_000 {
            let acc = g.next() >> 9; // |acc| < 2^23
            let m = g.next() & i32::MAX;
            let sigma = g.next() & i32::MAX;
            let t = round(i64::from(acc) * i64::from(m));
            let relu = t.clamp(0, 1023) as i16;
            assert_eq!(requantise(acc, m, 0), relu, "{acc} {m}");
            let leaky = if t < 0 {
                round(2 * t * i64::from(sigma))
            } else {
                t
            };
            let leaky = leaky.clamp(-1024, 1023) as i16;
            assert_eq!(requantise(acc, m, sigma), leaky, "{acc} {m} {sigma}");
            let identity = t.clamp(-1024, 1023) as i16;
            assert_eq!(requantise(acc, m, sigma_of(1.0)), identity, "{acc} {m}");
        }
    }

    #[test]
    fn mul_hi_round_16x16_is_exact() {
        let mut g = Lcg(3);
        let mut cases: Vec<(i32, i32)> = (0..50_000).map(|_| (g.next(), g.next())).collect();
        cases.extend([
            (i32::MIN, i32::MAX),
            (i32::MAX, i32::MAX),
            (i32::MIN, i32::MIN),
            (-1, 1),
            (-1, i32::MAX),
            (1, 1 << 30),
            (0, 5),
        ]);
        for (a, m) in cases {
            let want = ((i64::from(a) * i64::from(m) + (1i64 << 31)) >> 32) as i32;
            assert_eq!(mul_hi_round_16x16(a, m), want, "{a} {m}");
            assert_eq!(mul_hi_round(a, m), want, "{a} {m}");
        }
    }

    #[test]
    fn weight_words_split_into_two_int8() {
        for w0 in -127..=127i32 {
            for w1 in [-127i32, -1, 0, 1, 127] {
                let word = w0.wrapping_add(w1.wrapping_shl(24));
                assert_eq!(split_word(word), (w0, w1));
                let b = word.to_le_bytes();
                assert_eq!(i32::from(b[0] as i8), w0);
                assert_eq!(i32::from(b[3] as i8) - (w0 >> 31), w1);
            }
        }
    }

    #[test]
    fn group_dot_products_agree_with_plain_sums() {
        let mut g = Lcg(11);
        for n2 in [2usize, 4, 16, 64] {
            let w: Vec<[i32; 4]> = (0..n2)
                .map(|_| core::array::from_fn(|_| g.next() % 128))
                .collect();
            let x: Vec<i16> = (0..n2).map(|_| (g.next() % 1025) as i16).collect();
            let bias: [i32; 4] = core::array::from_fn(|_| g.next() % 4096);
            let mut words = Vec::new();
            for i in (0..n2).step_by(2) {
                let mut chunk = [0u8; 16];
                for (k, c) in chunk.chunks_exact_mut(4).enumerate() {
                    let (ii, pair) = (i + k / 2, k % 2);
                    let v = w[ii][2 * pair].wrapping_add(w[ii][2 * pair + 1].wrapping_shl(24));
                    c.copy_from_slice(&v.to_le_bytes());
                }
                words.push(chunk);
            }
            let mut rec = [0u8; 32];
            for p in 0..2 {
                let init =
                    (i64::from(bias[2 * p]) + (1 << 23)) + (i64::from(bias[2 * p + 1]) << 24);
                rec[8 * p..8 * p + 8].copy_from_slice(&init.to_le_bytes());
            }
            let (xs, _) = x.as_chunks::<2>();
            let want: [i32; 4] = core::array::from_fn(|c| {
                bias[c] + (0..n2).map(|i| w[i][c] * i32::from(x[i])).sum::<i32>()
            });
            assert_eq!(dot_group(&words, &rec, xs), want);
            assert_eq!(dot_group_bytes(&words, &rec, xs), want);
        }
    }

    #[test]
    fn input_quantisation_rounds_and_saturates() {
        // t = s·a + b with b = 1024.5: q = round_half_up(s·a).
        let q = |s: f32| quantise_input(s, 1.0, 1024.5);
        assert_eq!(q(0.0), 0);
        assert_eq!(q(0.49), 0);
        assert_eq!(q(0.5), 1);
        assert_eq!(q(-0.5), 0);
        assert_eq!(q(-0.51), -1);
        assert_eq!(q(1022.6), 1023);
        assert_eq!(q(1e9), 1023);
        assert_eq!(q(-1e9), -1024);
        assert_eq!(q(f32::INFINITY), 1023);
        assert_eq!(q(f32::NEG_INFINITY), -1024);
    }
}
