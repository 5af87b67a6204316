//! Integer arithmetic of int8 models, and the quantiser/encoder that writes `.pucl` files.
//!
//! # Runtime kernels
//! [`dot_i8`], [`requantise`] and [`quantise_input`] are the whole int8 arithmetic: an i32 accumulation of
//! i8 × i8 products, then a per-output-channel fixed-point multiplier `mult · 2^-shift` with
//! round-half-up, clamped to `[-127, 127]`. LeakyReLU is exact in this scheme: negative accumulators use a
//! second multiplier that already contains the slope.
//!
//! # Encoding (std or no_std callers, no allocation)
//! Describe a float MLP with [`FloatModelSpec`] (borrowed `f32` slices), then call [`encode_f32`] or
//! [`encode_int8`] with an output buffer ([`encoded_len_bound`] gives a sufficient size). Load the result
//! with [`ConstraintModel::from_bytes`](crate::ConstraintModel::from_bytes) to evaluate it, e.g. to
//! measure agreement between the two files; re-encode with the measured figures in [`Metadata`]
//! (encoding is deterministic).
//!
//! The int8 quantiser is symmetric (zero point 0): per-output-channel weight scales
//! `s_w[o] = max_i |W[o,i]| / 127`, per-tensor activation scales chosen from the calibration box so
//! that no activation can saturate inside it, int32 biases `round(b / (s_in · s_w))`, and the rigorous
//! logit error bound described in `FORMAT.md`.

use crate::format::{
    finish_frame, ModelError, ModelKind, Writer, HEADER_LEN, INT8_CHANNEL_LEN, MAX_BIAS_MAGNITUDE,
    MAX_INPUTS, MAX_LAYERS, MAX_NAME_LEN, MAX_STATE_DIM, MAX_WIDTH, SHIFT_RANGE, TRAILER_LEN,
};
use crate::model::Activation;

// ------------------------------------------------------------------------------------------------
// Runtime kernels
// ------------------------------------------------------------------------------------------------

/// Quantises a network input already divided by the input scale: `clamp(round(t), -127, 127)`.
/// NaN maps to 0 (states are checked to be finite before this is called).
#[inline]
pub fn quantise_input(t: f32) -> i8 {
    libm::roundf(t.clamp(-127.0, 127.0)) as i8
}

/// `Σ w[i] · x[i]` over the shorter of the two slices, with `w` holding i8 values as raw bytes.
///
/// With at most [`MAX_WIDTH`] terms the sum is bounded by `2^20` and cannot overflow.
#[inline(always)]
pub fn dot_i8(w: &[u8], x: &[i8]) -> i32 {
    w.iter().zip(x).fold(0i32, |acc, (&w, &x)| {
        acc.wrapping_add(i32::from(w as i8) * i32::from(x))
    })
}

/// Fixed-point requantisation: `clamp(round_half_up(acc · mult / 2^shift), -127, 127)`.
///
/// `mult ∈ [0, 2^31)` and `shift ∈ [1, 62]` (checked at load); the product is formed in i64, so it
/// cannot overflow for any i32 accumulator.
#[inline(always)]
pub fn requantise(acc: i32, mult: i32, shift: u8) -> i8 {
    let p = i64::from(acc) * i64::from(mult);
    let r = (p.wrapping_shr(u32::from(shift).wrapping_sub(1)) + 1) >> 1;
    r.clamp(-127, 127) as i8
}

/// One int8 hidden layer: for every output channel, bias + dot product, then requantisation with the
/// positive or negative (slope-scaled) multiplier. `weights` is `out × in_dim` i8, row-major; `channels`
/// holds one 18-byte record per output (see `FORMAT.md`).
#[inline]
pub(crate) fn hidden_layer_i8(
    weights: &[u8],
    channels: &[u8],
    in_dim: usize,
    x: &[i8; MAX_WIDTH],
    y: &mut [i8; MAX_WIDTH],
) {
    if in_dim == 0 {
        return;
    }
    let (records, _) = channels.as_chunks::<INT8_CHANNEL_LEN>();
    for ((out, row), ch) in y.iter_mut().zip(weights.chunks_exact(in_dim)).zip(records) {
        let bias = i32::from_le_bytes([ch[0], ch[1], ch[2], ch[3]]);
        let acc = bias.wrapping_add(dot_i8(row, x));
        *out = if acc >= 0 {
            requantise(
                acc,
                i32::from_le_bytes([ch[8], ch[9], ch[10], ch[11]]),
                ch[16],
            )
        } else {
            requantise(
                acc,
                i32::from_le_bytes([ch[12], ch[13], ch[14], ch[15]]),
                ch[17],
            )
        };
    }
}

/// The int8 output layer (one channel): bias + dot product, the int32 accumulator compared with the
/// integer threshold.
#[inline]
pub(crate) fn output_i8(weights: &[u8], channels: &[u8], x: &[i8; MAX_WIDTH]) -> i32 {
    match channels.first_chunk::<4>() {
        Some(b) => i32::from_le_bytes(*b).wrapping_add(dot_i8(weights, x)),
        None => 0,
    }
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
}

impl<'a> Metadata<'a> {
    /// Metadata with the given names and seed and unknown (NaN) figures.
    pub const fn new(env: &'a str, state_names: &'a [&'a str], seed: u64) -> Self {
        Metadata {
            env,
            state_names,
            seed,
            float_iou: f32::NAN,
            quant_iou: f32::NAN,
            agreement: f32::NAN,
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
        {
            return Err(ModelError::InvalidSpec);
        }
        Ok(())
    }
}

/// A buffer size that is always sufficient for [`encode_f32`] or [`encode_int8`] of `spec` with `meta`.
pub fn encoded_len_bound(spec: &FloatModelSpec<'_>, meta: &Metadata<'_>) -> usize {
    let n_in = spec.inputs.len();
    let mut n = HEADER_LEN + TRAILER_LEN + 64 + 3 * 5 + n_in * (1 + 16);
    for l in spec.layers {
        n += 32 + l.in_dim * l.out_dim * 4 + l.out_dim * INT8_CHANNEL_LEN;
    }
    n += 5 + meta.env.len() + 5 + 10 + 12;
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
    input_scale: f32,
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
    put_f32s(w, 2 * n_in, |k| {
        if k % 2 == 0 {
            spec.mean[k / 2]
        } else {
            spec.scale[k / 2]
        }
    })?;
    put_f32s(w, 2 * n_in, |k| {
        if k % 2 == 0 {
            range[k / 2].0
        } else {
            range[k / 2].1
        }
    })?;
    w.put(&input_scale)?;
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
    w.put(&meta.agreement)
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
    put_head(&mut w, ModelKind::F32, spec, &range, 0.0)?;
    for l in spec.layers {
        w.put(&(l.out_dim as u32))?;
        w.put(&l.activation)?;
        put_f32s(&mut w, l.in_dim * l.out_dim, |k| {
            l.weight(k / l.in_dim, k % l.in_dim)
        })?;
        put_f32s(&mut w, l.out_dim, |o| l.bias(o))?;
        w.put(&0.0f32)?;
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

/// `(mult, shift)` with `mult · 2^-shift ≈ m`, `mult ∈ [2^30, 2^31)` when possible; `(0, 1)` for `m` too
/// small to ever change an i32 accumulator's requantised value.
fn fixed_point(m: f64) -> Result<(i32, u8), ModelError> {
    if m <= 0.0 || m < libm::ldexp(1.0, -40) {
        return Ok((0, 1));
    }
    let (_, e) = libm::frexp(m); // m = f · 2^e, f ∈ [0.5, 1)
    let mut shift = 31 - e;
    if shift < SHIFT_RANGE.0 as i32 {
        return Err(ModelError::LimitsExceeded);
    }
    shift = shift.min(SHIFT_RANGE.1 as i32);
    let mut mult = libm::round(libm::ldexp(m, shift));
    if mult >= 2147483648.0 {
        if shift == SHIFT_RANGE.0 as i32 {
            return Err(ModelError::LimitsExceeded);
        }
        shift -= 1;
        mult = libm::round(libm::ldexp(m, shift));
    }
    Ok((mult as i32, shift as u8))
}

/// Per-neuron bookkeeping of the int8 quantiser (f64, over the calibration box).
#[derive(Clone, Copy)]
struct Bounds {
    /// Interval of the exact float activation.
    lo: [f64; MAX_WIDTH],
    hi: [f64; MAX_WIDTH],
    /// Bound on |int8-path value − exact float value|.
    e_int: [f64; MAX_WIDTH],
    /// Bound on |f32 reference value − exact float value|.
    e_f32: [f64; MAX_WIDTH],
}

/// Relative rounding bound of an f32 dot product of length `n` plus bias (`(n + 2) · 2^-24`, padded).
fn gamma(n: usize) -> f64 {
    1.01 * (n as f64 + 2.0) * libm::ldexp(1.0, -24)
}

/// Number of sub-boxes the calibrated box is split into for interval propagation (per input:
/// `⌊SUB_BOXES^(1/n_in)⌋` slices, at least 1).
const SUB_BOXES: f64 = 4096.0;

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

    // Normalised box (computed as the runtime does, in f32) and the input scale.
    let mut b = Bounds {
        lo: [0.0; MAX_WIDTH],
        hi: [0.0; MAX_WIDTH],
        e_int: [0.0; MAX_WIDTH],
        e_f32: [0.0; MAX_WIDTH],
    };
    let mut max_abs = 0.0f64;
    for (j, r) in range.iter().enumerate().take(n_in) {
        let u0 = ((r.0 - spec.mean[j]) * spec.scale[j]) as f64;
        let u1 = ((r.1 - spec.mean[j]) * spec.scale[j]) as f64;
        if !u0.is_finite() || !u1.is_finite() {
            return Err(ModelError::InvalidCalibration);
        }
        b.lo[j] = u0.min(u1);
        b.hi[j] = u0.max(u1);
        max_abs = max_abs.max(b.lo[j].abs()).max(b.hi[j].abs());
    }
    let input_scale = if max_abs > 0.0 {
        f32_up(max_abs / 127.0 * (1.0 + 1e-6))
    } else {
        1.0 / 127.0
    };
    let inv = 1.0 / input_scale;
    if !(input_scale > 0.0 && input_scale.is_finite() && inv.is_finite()) {
        return Err(ModelError::LimitsExceeded);
    }
    let mut s_in = input_scale as f64;
    for j in 0..n_in {
        // Rounding to the grid, plus the f32 rounding of `u · (1/s)` at |t| ≤ 127.
        b.e_int[j] = s_in * (0.5 + 1e-4);
    }

    let mut pre = [[(f64::INFINITY, f64::NEG_INFINITY); MAX_WIDTH]; MAX_LAYERS];
    pre_activation_ranges(spec, &b.lo, &b.hi, &mut pre);
    // Range equalisation: LeakyReLU is positively homogeneous, so scaling hidden neuron o by c > 0 and
    // the next layer's column o by 1/c leaves the real-valued function unchanged. Scaling each neuron
    // towards the layer's largest range lets one per-tensor activation scale fit every neuron.
    let mut c = [[1.0f64; MAX_WIDTH]; MAX_LAYERS + 1];
    for (k, l) in spec.layers.iter().enumerate().take(spec.layers.len() - 1) {
        let r = |p: (f64, f64)| p.0.abs().max(p.1.abs());
        let r_max = pre[k]
            .iter()
            .take(l.out_dim)
            .map(|&p| r(p))
            .fold(0.0, f64::max);
        for o in 0..l.out_dim {
            let r_o = r(pre[k][o]);
            if r_o > 0.0 && r_max > 0.0 {
                c[k + 1][o] = libm::sqrt(r_max / r_o).min(1e3);
                pre[k][o] = (pre[k][o].0 * c[k + 1][o], pre[k][o].1 * c[k + 1][o]);
            }
        }
    }

    let mut w = Writer::new(out, HEADER_LEN);
    put_head(&mut w, ModelKind::Int8, spec, &range[..n_in], input_scale)?;

    let mut bound = 0.0f64;
    let mut threshold_int = 0i32;
    for (k, l) in spec.layers.iter().enumerate() {
        let last = k + 1 == spec.layers.len();
        let (n, m) = (l.in_dim, l.out_dim);
        let (c_in, c_out) = (c[k], c[k + 1]);
        let weight = |o: usize, i: usize| l.weight(o, i) as f64 * c_out[o] / c_in[i];
        // Per-output-channel weight scales and the quantised values' error terms.
        let mut s_w = [0f32; MAX_WIDTH];
        let mut q_b = [0i32; MAX_WIDTH];
        let mut next = Bounds {
            lo: [0.0; MAX_WIDTH],
            hi: [0.0; MAX_WIDTH],
            e_int: [0.0; MAX_WIDTH],
            e_f32: [0.0; MAX_WIDTH],
        };
        let mut dz = [0f64; MAX_WIDTH];
        let mut f32_err = [0f64; MAX_WIDTH];
        for o in 0..m {
            let row_max = (0..n).map(|i| weight(o, i).abs()).fold(0.0, f64::max);
            let bias = l.bias(o) as f64 * c_out[o];
            let for_bias = bias.abs() / (s_in * libm::ldexp(1.0, 29));
            let s = (row_max / 127.0).max(for_bias);
            let s = if s > 0.0 { f32_up(s) } else { 1.0 };
            if !(s.is_finite() && s > 0.0) {
                return Err(ModelError::LimitsExceeded);
            }
            s_w[o] = s;
            let s = s as f64;
            let qb = libm::round(bias / (s_in * s))
                .clamp(-(MAX_BIAS_MAGNITUDE as f64), MAX_BIAS_MAGNITUDE as f64);
            q_b[o] = qb as i32;
            let (mut zlo, mut zhi) = (bias, bias);
            let mut d = (qb * s_in * s - bias).abs();
            let mut mag = bias.abs();
            let mut ef = 0.0;
            for i in 0..n {
                let wf = weight(o, i);
                let qw = libm::round(wf / s).clamp(-127.0, 127.0);
                let a_abs = (b.lo[i].abs().max(b.hi[i].abs()) + b.e_int[i]).min(127.0 * s_in);
                d += (qw * s - wf).abs() * a_abs + wf.abs() * b.e_int[i];
                let (p, q) = (wf * b.lo[i], wf * b.hi[i]);
                zlo += p.min(q);
                zhi += p.max(q);
                mag += wf.abs() * (b.lo[i].abs().max(b.hi[i].abs()) + b.e_f32[i]);
                ef += wf.abs() * b.e_f32[i];
            }
            dz[o] = d;
            // f32 reference: propagated error plus the rounding of this dot product (and of the slope).
            f32_err[o] = ef + gamma(n) * mag + libm::ldexp(1.0, -23) * mag;
            // Both the whole-box interval and the union over sub-boxes contain the true range.
            next.lo[o] = zlo.max(pre[k][o].0);
            next.hi[o] = zhi.min(pre[k][o].1);
        }
        // Layer record: out_dim, activation, weights, channels, out_scale.
        w.put(&(m as u32))?;
        w.put(&l.activation)?;
        w.put_bytes_with(n * m, |region| {
            for (kk, byte) in region.iter_mut().enumerate() {
                let (o, i) = (kk / n, kk % n);
                let q = libm::round(weight(o, i) / s_w[o] as f64).clamp(-127.0, 127.0);
                *byte = (q as i8) as u8;
            }
            Ok(())
        })?;
        if last {
            let ls = s_in * s_w[0] as f64;
            let d = spec.threshold as f64;
            let ld = libm::log(d / (1.0 - d));
            let t = libm::floor(ld / ls) + 1.0; // acc ≥ t  ⇔  acc · ls > logit(d)
            if t.is_nan() || t.abs() >= 2147483647.0 {
                return Err(ModelError::LimitsExceeded);
            }
            threshold_int = t as i32;
            w.put_bytes_with(INT8_CHANNEL_LEN, |c| {
                c.fill(0);
                c[0..4].copy_from_slice(&q_b[0].to_le_bytes());
                c[4..8].copy_from_slice(&s_w[0].to_le_bytes());
                Ok(())
            })?;
            w.put(&0.0f32)?;
            // The threshold compare is exact in the integer domain; the f32 reference computes logit(d)
            // in f32 (a few ulp).
            bound = dz[0] + f32_err[0] + 1e-6 * (1.0 + ld.abs());
            break;
        }
        // Activation scale of this layer's output: the int8-path pre-activation can reach
        // [zlo − Δz, zhi + Δz]; keep half an LSB of headroom so requantisation never clamps.
        let act = |z: f64| {
            if z >= 0.0 {
                z
            } else {
                z * l.activation.negative_slope() as f64
            }
        };
        let reach = (0..m)
            .map(|o| {
                act(next.lo[o] - dz[o])
                    .abs()
                    .max(act(next.hi[o] + dz[o]).abs())
            })
            .fold(0.0, f64::max);
        let s_out = if reach > 0.0 {
            f32_up(reach / 126.5)
        } else {
            1.0 / 127.0
        };
        if !(s_out.is_finite() && s_out > 0.0) {
            return Err(ModelError::LimitsExceeded);
        }
        let s_out64 = s_out as f64;
        let slope = l.activation.negative_slope() as f64;
        let mut records = [[0u8; INT8_CHANNEL_LEN]; MAX_WIDTH];
        for o in 0..m {
            let s = s_w[o] as f64;
            let m_pos = s_in * s / s_out64;
            let (mp, sp) = fixed_point(m_pos)?;
            let (mn, sn) = fixed_point(m_pos * slope)?;
            let real = |mult: i32, shift: u8| mult as f64 * libm::ldexp(1.0, -(shift as i32));
            // Largest accumulator of either sign inside the box, and the error of the fixed-point
            // multiplier (positive or slope-scaled negative) at that accumulator.
            let acc_pos = (next.hi[o] + dz[o]).max(0.0) / (s_in * s) + 1.0;
            let acc_neg = (dz[o] - next.lo[o]).max(0.0) / (s_in * s) + 1.0;
            let (rp, rn) = (real(mp, sp), real(mn, sn));
            if acc_pos * rp > 127.5 || acc_neg * rn > 127.5 {
                return Err(ModelError::LimitsExceeded);
            }
            let mult_err = ((rp - m_pos).abs() * acc_pos).max((rn - m_pos * slope).abs() * acc_neg);
            next.e_int[o] = dz[o] + s_out64 * (0.5 + mult_err);
            next.e_f32[o] = f32_err[o];
            next.lo[o] = act(next.lo[o]);
            next.hi[o] = act(next.hi[o]);
            let r = &mut records[o];
            r[0..4].copy_from_slice(&q_b[o].to_le_bytes());
            r[4..8].copy_from_slice(&s_w[o].to_le_bytes());
            r[8..12].copy_from_slice(&mp.to_le_bytes());
            r[12..16].copy_from_slice(&mn.to_le_bytes());
            r[16] = sp;
            r[17] = sn;
        }
        w.put_bytes_with(m * INT8_CHANNEL_LEN, |c| {
            for (dst, src) in c.chunks_exact_mut(INT8_CHANNEL_LEN).zip(&records) {
                dst.copy_from_slice(src);
            }
            Ok(())
        })?;
        w.put(&s_out)?;
        b = next;
        s_in = s_out64;
    }
    let bound = f32_up(bound * (1.0 + 1e-6));
    put_tail(&mut w, spec, threshold_int, bound, meta)?;
    let body_len = w.pos() - HEADER_LEN;
    finish_frame(out, body_len)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requantise_rounds_half_up_and_clamps() {
        // mult/2^shift = 0.5
        assert_eq!(requantise(3, 1 << 30, 31), 2); // 1.5 -> 2
        assert_eq!(requantise(-3, 1 << 30, 31), -1); // -1.5 -> -1
        assert_eq!(requantise(5, 1 << 30, 31), 3); // 2.5 -> 3
        assert_eq!(requantise(4, 1 << 30, 31), 2);
        assert_eq!(requantise(1000, 1 << 30, 31), 127);
        assert_eq!(requantise(-1000, 1 << 30, 31), -127);
        assert_eq!(requantise(i32::MIN, i32::MAX, 1), -127);
        assert_eq!(requantise(i32::MAX, i32::MAX, 62), 1); // ≈ 0.99999999 rounds to 1
        assert_eq!(requantise(1000, 1 << 30, 62), 0);
        assert_eq!(requantise(7, 0, 1), 0);
    }

    #[test]
    fn dot_and_input() {
        let w = [(-2i8) as u8, 3, 127];
        assert_eq!(dot_i8(&w, &[5, -1, 1]), -10 - 3 + 127);
        assert_eq!(dot_i8(&w, &[1]), -2);
        assert_eq!(quantise_input(126.6), 127);
        assert_eq!(quantise_input(1e9), 127);
        assert_eq!(quantise_input(-1e9), -127);
        assert_eq!(quantise_input(-0.5), -1);
        assert_eq!(quantise_input(0.49), 0);
    }

    #[test]
    fn fixed_point_is_accurate() {
        for &m in &[1e-9, 3.7e-4, 0.01, 0.5, 0.999_999_9, 1.0, 3.0, 1000.0] {
            let (mult, shift) = fixed_point(m).unwrap();
            assert!((1 << 30..=i32::MAX).contains(&mult), "m={m} mult={mult}");
            let got = mult as f64 * libm::ldexp(1.0, -(shift as i32));
            assert!(((got - m) / m).abs() < 1e-9, "m={m} got={got}");
        }
        assert_eq!(fixed_point(0.0).unwrap(), (0, 1));
        assert_eq!(fixed_point(1e-20).unwrap(), (0, 1));
        assert_eq!(fixed_point(1e12), Err(ModelError::LimitsExceeded));
    }
}
