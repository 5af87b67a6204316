//! The int8 quantiser, [`encode_int8`], in the order it works:
//!
//! 1. [`check_scratch`]: every hidden layer fits the device's evaluation scratch;
//! 2. [`calibrated_box`]: the per-input range of the calibration states (stored in the file);
//! 3. [`input_grids`]: each input's 11-bit grid and the runtime's affine map to it;
//! 4. interval propagation of the float MLP over the box (`ranges.rs`);
//! 5. per layer, [`quantise_channels`]: each channel's accumulator unit, int8 weights, integer bias and
//!    what the quantisation costs (error bounds, pre-activation interval); written by
//!    [`put_layer_weights`];
//! 6. per hidden layer, [`activation_scales`] and [`requantisation`]: the fixed-point multipliers and
//!    the next layer's inputs (written by [`put_group_records`]); for the output layer,
//!    [`output_layer`]: the logit scale, the integer threshold and the logit error bound.
//!
//! The arithmetic is the one `FORMAT.md` ("Quantisation", "Error bound") describes, in f64.

use super::body::{put_head, put_tail};
use super::ranges::pre_activation_ranges;
use super::spec::{FloatLayer, FloatModelSpec, Metadata};
use crate::format::Activation;
use crate::format::{
    finish_frame, round_up_to_group, ModelError, ModelKind, Writer, HEADER_LEN, HIDDEN_SHIFT,
    INT8_GROUP, INT8_GROUP_LEN, INT8_OUTPUT_LEN, LANE_LIMIT, MAX_INPUTS, MAX_LAYERS, MAX_SCRATCH,
    MAX_WIDTH,
};
use crate::kernel::{floor_short, input_map, short_slope, sigma_of, InputMap, Q_TARGET};
use crate::verdict::{logit_f64, logit_scale_ok, threshold_int_of};

/// Largest requantisation multiplier `M` (`M · 2^32` must stay below `2^31`).
const M_MAX: f64 = 0.24;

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

/// What the quantiser chose and knows for each output channel `o` of one layer.
struct Channels {
    /// The accumulator unit `u[o]`: the real value of one unit of the channel's accumulator (its
    /// weights are `round(W'[o,i] / u[o])`).
    u: [f64; MAX_WIDTH],
    /// The integer bias `round(b'[o] / u[o])`.
    q_b: [i32; MAX_WIDTH],
    /// Bound on |int8 pre-activation − exact float pre-activation| over the box.
    dz: [f64; MAX_WIDTH],
    /// Bound on |f32 reference pre-activation − exact float pre-activation| over the box.
    f32_err: [f64; MAX_WIDTH],
    /// Interval of the exact float pre-activation over the box.
    z_lo: [f64; MAX_WIDTH],
    z_hi: [f64; MAX_WIDTH],
}

/// What the output layer contributes to the file.
struct Output {
    /// The logit scale `ℓ` (f32, exactly the output channel's accumulator unit).
    logit_scale: f32,
    /// The integer threshold `T`.
    threshold_int: i32,
    /// The logit error bound `B` before it is rounded up to f32.
    bound: f64,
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
    check_scratch(spec)?;
    let n_in = spec.inputs.len();
    let range = calibrated_box(spec, calibration)?;
    let (mut x, quant_ab) = input_grids(spec, &range)?;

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

    // Layer records: out_dim, activation, weights, channel records, shift.
    let Some((last, hidden)) = spec.layers.split_last() else {
        return Err(ModelError::InvalidSpec); // unreachable: `validate` requires a layer
    };
    for (l, pre) in hidden.iter().zip(&pre) {
        let c = quantise_channels(l, &x, pre, false)?;
        put_layer_weights(&mut w, l, &x, &c, false)?;
        let (s_out, mult) = activation_scales(l, &c)?;
        let (mults, next) = requantisation(l, &c, &s_out, &mult)?;
        put_group_records(&mut w, l.out_dim, &c.q_b, &mults)?;
        w.put(&HIDDEN_SHIFT)?;
        x = next;
    }
    let c = quantise_channels(last, &x, &pre[hidden.len()], true)?;
    put_layer_weights(&mut w, last, &x, &c, true)?;
    w.put(&0u8)?;
    let output = output_layer(spec.threshold, &c)?;

    let bound = f32_up(output.bound * (1.0 + 1e-6));
    put_tail(&mut w, spec, output.threshold_int, bound, meta)?;
    let body_len = w.pos() - HEADER_LEN;
    // Now that the logit scale is known, rewrite the head (same length: only an f32 changes).
    let mut head = Writer::new(out, HEADER_LEN);
    put_head(
        &mut head,
        ModelKind::Int8,
        spec,
        &range[..n_in],
        &quant_ab[..n_in],
        output.logit_scale,
    )?;
    finish_frame(out, body_len)
}

/// Step 1: the network inputs, and every hidden layer's inputs and outputs, fit the evaluation scratch
/// (`⌈in⌉₄ + ⌈out⌉₄ ≤ MAX_SCRATCH`, what the loader checks).
fn check_scratch(spec: &FloatModelSpec<'_>) -> Result<(), ModelError> {
    let hidden = spec.layers.split_last().map_or(&[][..], |(_, h)| h);
    if round_up_to_group(spec.inputs.len()) > MAX_SCRATCH
        || hidden
            .iter()
            .any(|l| round_up_to_group(l.in_dim) + round_up_to_group(l.out_dim) > MAX_SCRATCH)
    {
        return Err(ModelError::LimitsExceeded);
    }
    Ok(())
}

/// Step 2: the calibrated box, in state units: per network input the minimum and maximum over the
/// calibration states (`InvalidCalibration` if there are none, or one has the wrong length or a
/// non-finite entry).
fn calibrated_box<S: AsRef<[f32]>>(
    spec: &FloatModelSpec<'_>,
    calibration: impl IntoIterator<Item = S>,
) -> Result<[(f32, f32); MAX_INPUTS], ModelError> {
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
    Ok(range)
}

/// Step 3: per input, the normalised interval (computed as the f32 path does), its centre and step, and
/// the runtime's affine map `t = s·a + b`, `q = trunc(t) − 1024 = round((u − centre) / step)`; returns
/// what the first layer knows about its inputs and the maps `(a, b)`.
fn input_grids(
    spec: &FloatModelSpec<'_>,
    range: &[(f32, f32); MAX_INPUTS],
) -> Result<(Inputs, [(f32, f32); MAX_INPUTS]), ModelError> {
    let mut x = NO_INPUTS;
    let mut quant_ab = [(0f32, 0f32); MAX_INPUTS];
    for (j, r) in range.iter().enumerate().take(spec.inputs.len()) {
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
    Ok((x, quant_ab))
}

/// The real weight of layer `l` from integer input `i` (whose unit is `x.scale[i]`) to output `o`.
fn real_weight(l: &FloatLayer<'_>, x: &Inputs, o: usize, i: usize) -> f64 {
    l.weight(o, i) as f64 * x.scale[i]
}

/// A real weight `wq` in accumulator units `s`, rounded to int8 (`[−127, 127]`).
fn int8_weight(wq: f64, s: f64) -> f64 {
    libm::round(wq / s).clamp(-127.0, 127.0)
}

/// Step 5a: the accumulator unit `s` of channel `o` and its integer bias: the smallest unit (from
/// `max_i |W'[o,i]| / 127` up, ×1.0625 per try) for which the accumulator stays inside `±2^23` for any
/// inputs in `[−1024, 1023]`. The output layer's unit is an f32 (it is stored as the logit scale).
fn accumulator_unit(
    l: &FloatLayer<'_>,
    x: &Inputs,
    o: usize,
    bias: f64,
    last: bool,
) -> Result<(f64, f64), ModelError> {
    let n = l.in_dim;
    let wq = |i: usize| real_weight(l, x, o, i);
    let row_max = (0..n).map(|i| wq(i).abs()).fold(0.0, f64::max);
    let mut s = if row_max > 0.0 {
        row_max / 127.0
    } else if bias != 0.0 {
        bias.abs() / (0.5 * LANE_LIMIT as f64)
    } else {
        1.0
    };
    let mut tries = 0;
    let qb = loop {
        if last {
            // The logit scale is stored as f32: make it exact.
            s = f32_up(s) as f64;
        }
        let qb = libm::round(bias / s);
        let sum: f64 = (0..n).map(|i| int8_weight(wq(i), s).abs()).sum();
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
    Ok((s, qb))
}

/// Step 5: every channel of layer `l` quantised ([`accumulator_unit`]), with the bound on its
/// pre-activation error (int8 and f32 paths) and its pre-activation interval (the whole-box interval
/// intersected with `pre`, the union over sub-boxes: both contain the true range).
fn quantise_channels(
    l: &FloatLayer<'_>,
    x: &Inputs,
    pre: &[(f64, f64); MAX_WIDTH],
    last: bool,
) -> Result<Channels, ModelError> {
    let n = l.in_dim;
    // The real weight on integer input i, and the bias with the inputs' offsets folded in.
    let wq = |o: usize, i: usize| real_weight(l, x, o, i);
    let bias_of = |o: usize| {
        l.bias(o) as f64
            + (0..n)
                .map(|i| l.weight(o, i) as f64 * x.off[i])
                .sum::<f64>()
    };
    let mut c = Channels {
        u: [0.0; MAX_WIDTH],
        q_b: [0; MAX_WIDTH],
        dz: [0.0; MAX_WIDTH],
        f32_err: [0.0; MAX_WIDTH],
        z_lo: [0.0; MAX_WIDTH],
        z_hi: [0.0; MAX_WIDTH],
    };
    for (o, pre) in pre.iter().enumerate().take(l.out_dim) {
        let bias = bias_of(o);
        let (s, qb) = accumulator_unit(l, x, o, bias, last)?;
        c.u[o] = s;
        c.q_b[o] = qb as i32;
        let (mut zlo, mut zhi) = (l.bias(o) as f64, l.bias(o) as f64);
        let mut d = (qb * s - bias).abs();
        let mut mag = (l.bias(o) as f64).abs();
        let mut ef = 0.0;
        for i in 0..n {
            let wf = l.weight(o, i) as f64;
            let qw = int8_weight(wq(o, i), s);
            d += (qw * s - wq(o, i)).abs() * x.q_abs[i] + wf.abs() * x.e_int[i];
            let (p, q) = (wf * x.lo[i], wf * x.hi[i]);
            zlo += p.min(q);
            zhi += p.max(q);
            mag += wf.abs() * (x.lo[i].abs().max(x.hi[i].abs()) + x.e_f32[i]);
            ef += wf.abs() * x.e_f32[i];
        }
        c.dz[o] = d;
        // f32 reference: propagated error plus the rounding of this dot product (and of the slope).
        c.f32_err[o] = ef + gamma(n) * mag + libm::ldexp(1.0, -23) * mag;
        // Both the whole-box interval and the union over sub-boxes contain the true range.
        c.z_lo[o] = zlo.max(pre.0);
        c.z_hi[o] = zhi.min(pre.1);
    }
    Ok(c)
}

/// Step 5b: the start of a layer record — out_dim, activation and the weights (`FORMAT.md`): the output
/// layer's i8 weights and its i32 bias record, or a hidden layer's weight words.
fn put_layer_weights(
    w: &mut Writer<'_>,
    l: &FloatLayer<'_>,
    x: &Inputs,
    c: &Channels,
    last: bool,
) -> Result<(), ModelError> {
    let (n, m) = (l.in_dim, l.out_dim);
    w.put(&(m as u32))?;
    w.put(&if last {
        l.activation
    } else {
        int8_activation(l.activation)
    })?;
    let qw = |o: usize, i: usize| -> i32 {
        if o < m {
            int8_weight(real_weight(l, x, o, i), c.u[o]) as i32
        } else {
            0
        }
    };
    if last {
        // Output layer: i8 weights and an i32 bias.
        w.put_aligned_bytes_with(n, |region| {
            for (i, byte) in region.iter_mut().enumerate() {
                *byte = qw(0, i) as i8 as u8;
            }
            Ok(())
        })?;
        w.put_aligned_bytes_with(INT8_OUTPUT_LEN, |r| {
            r.copy_from_slice(&c.q_b[0].to_le_bytes());
            Ok(())
        })
    } else {
        // Per group of four channels and per pair of inputs (i, i+1): W01(i), W23(i), W01(i+1),
        // W23(i+1), with Wcd(i) = w[c,i] + w[d,i]·2^24; an odd in_dim gets a zero input.
        let n2 = n.next_multiple_of(2);
        let groups = m.div_ceil(INT8_GROUP);
        w.put_aligned_bytes_with(groups * n2 * 8, |region| {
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
        })
    }
}

/// Step 6a: the output activation scale `s_out[o]` of each channel of hidden layer `l`, chosen so that
/// `φ(ẑ)` stays within `Q_TARGET` steps over the box, and the real multiplier `M[o] = u[o] / s_out[o]`
/// (`LimitsExceeded` if one reaches `2^31` in units of `2^-32`).
#[allow(clippy::type_complexity)]
fn activation_scales(
    l: &FloatLayer<'_>,
    c: &Channels,
) -> Result<([f64; MAX_WIDTH], [f64; MAX_WIDTH]), ModelError> {
    let m = l.out_dim;
    let slope = l.activation.negative_slope() as f64;
    let act = |z: f64| if z >= 0.0 { z } else { z * slope };
    let mut reach = [0f64; MAX_WIDTH];
    for (o, r) in reach.iter_mut().enumerate().take(m) {
        *r = act(c.z_lo[o] - c.dz[o])
            .abs()
            .max(act(c.z_hi[o] + c.dz[o]).abs());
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
        let so = (r / Q_TARGET).max(c.u[o] / M_MAX);
        // The multiplier rounded down to 8 significant bits (a short multiplier, `kernel::Short`),
        // and the activation scale it implies: s_out = u / M̂ ≥ so, so no activation moves nearer
        // the clamp, and the requantisation has no multiplier error.
        let m_hat = short_down(c.u[o] / so)?;
        mult[o] = m_hat;
        s_out[o] = c.u[o] / m_hat;
        m_max = m_max.max(mult[o]);
    }
    // Multipliers in units of 2^-32: m = round(M·2^32) < 2^31 since M ≤ M_MAX.
    if m_max * libm::ldexp(1.0, 32) >= 2147483647.0 {
        return Err(ModelError::LimitsExceeded);
    }
    Ok((s_out, mult))
}

/// The largest multiplier `M̂ ≤ mult` with at most 8 significant bits in units of `2^-32`
/// (`M̂·2^32 = m8·2^k`, `m8 < 2^8`): what the loader finds as a `kernel::Short`, so that ARMv6-M
/// requantises with one 32-bit multiply. `LimitsExceeded` if that is 0 (`mult < 2^-32`).
fn short_down(mult: f64) -> Result<f64, ModelError> {
    let m = floor_short(mult * libm::ldexp(1.0, 32));
    if (1.0..2147483648.0).contains(&m) {
        Ok(m * libm::ldexp(1.0, -32))
    } else {
        Err(ModelError::LimitsExceeded)
    }
}

/// A hidden layer's activation as an int8 file stores it: a LeakyReLU's slope rounded to a short
/// fixed-point slope (`kernel::short_slope`; the error bound accounts for the difference), the
/// identity unchanged.
fn int8_activation(a: Activation) -> Activation {
    match a {
        Activation::LeakyRelu { slope } => Activation::LeakyRelu {
            slope: short_slope(slope),
        },
        Activation::Identity => Activation::Identity,
    }
}

/// Step 6b: the fixed-point multipliers of hidden layer `l` and what the next layer knows about its
/// inputs (this layer's activations: scale, interval, error bounds). `LimitsExceeded` if an activation
/// could reach the clamp inside the box.
fn requantisation(
    l: &FloatLayer<'_>,
    c: &Channels,
    s_out: &[f64; MAX_WIDTH],
    mult: &[f64; MAX_WIDTH],
) -> Result<([i32; MAX_WIDTH], Inputs), ModelError> {
    let slope = l.activation.negative_slope() as f64;
    let act = |z: f64| if z >= 0.0 { z } else { z * slope };
    // The int8 file's slope (short, `int8_activation`); `slope` is the float model's.
    let sigma = sigma_of(int8_activation(l.activation).negative_slope());
    let sig = sigma as f64 * libm::ldexp(1.0, -31);
    let unit = libm::ldexp(1.0, -32);
    let mut mults = [0i32; MAX_WIDTH];
    let mut next = NO_INPUTS;
    for o in 0..l.out_dim {
        let mi = libm::round(mult[o] * libm::ldexp(1.0, 32)) as i32;
        mults[o] = mi;
        let m_pos = mi as f64 * unit;
        // Largest accumulator of either sign inside the box.
        let acc_pos = (c.z_hi[o] + c.dz[o]).max(0.0) / c.u[o];
        let acc_neg = (c.dz[o] - c.z_lo[o]).max(0.0) / c.u[o];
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
            mult_err = mult_err.max(0.5 * sig + (sig * m_pos - mult[o] * slope).abs() * acc_neg);
        }
        let e = c.dz[o] + s_out[o] * (0.5 + mult_err);
        let (lo, hi) = (act(c.z_lo[o]), act(c.z_hi[o]));
        next.off[o] = 0.0;
        next.scale[o] = s_out[o];
        next.lo[o] = lo;
        next.hi[o] = hi;
        next.e_int[o] = e;
        next.e_f32[o] = c.f32_err[o];
        next.q_abs[o] = ((lo.abs().max(hi.abs()) + e) / s_out[o]).min(1024.0);
    }
    Ok((mults, next))
}

/// Step 6c: a hidden layer's group records — per group of four channels the two initial pair
/// accumulators `(b₀ + 2^23) + b₁·2^24` (i64 LE) and the four multipliers (padding channels empty).
fn put_group_records(
    w: &mut Writer<'_>,
    m: usize,
    q_b: &[i32; MAX_WIDTH],
    mults: &[i32; MAX_WIDTH],
) -> Result<(), ModelError> {
    let groups = m.div_ceil(INT8_GROUP);
    w.put_aligned_bytes_with(groups * INT8_GROUP_LEN, |region| {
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
}

/// Step 6 for the output layer: the logit scale `ℓ` (its one channel's accumulator unit, an f32), the
/// integer threshold `T` for the threshold `d`, and the logit error bound `B`.
fn output_layer(d: f32, c: &Channels) -> Result<Output, ModelError> {
    let u = c.u[0];
    let logit_scale = u as f32;
    if !logit_scale_ok(logit_scale) {
        return Err(ModelError::LimitsExceeded);
    }
    let ls = logit_scale as f64;
    let ld = logit_f64(d);
    // acc ≥ T  ⇔  acc · ls > logit(d), exactly (see `threshold_int_of`); the loader recomputes it.
    let threshold_int = threshold_int_of(d, logit_scale).ok_or(ModelError::LimitsExceeded)?;
    // The accumulator times the f32 logit scale is the int8 logit; its unit differs from u[0]
    // by the f32 rounding, which scales the whole logit (relative 2^-24).
    let max_logit = c.z_lo[0].abs().max(c.z_hi[0].abs()) + c.dz[0];
    // The threshold compare is exact in the integer domain; the f32 reference computes logit(d)
    // in f32 (a few ulp).
    let bound = c.dz[0] + c.f32_err[0] + max_logit * ((ls - u).abs() / u) + 1e-6 * (1.0 + ld.abs());
    Ok(Output {
        logit_scale,
        threshold_int,
        bound,
    })
}
