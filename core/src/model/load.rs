//! Loading: [`ConstraintModel::from_bytes`] checks the frame and validates every field of the body once
//! (`FORMAT.md`, "Exact validation"), and lays out each layer's place in the int8 evaluation scratch.

use super::layer::{pair_biases, LayerView, EMPTY_LAYER};
use super::ConstraintModel;
use crate::format::{
    f32_at, i32_at, is_ratio, round_up_to_group, split_frame, Activation, ModelError, ModelKind,
    Reader, HEADER_LEN, HIDDEN_SHIFT, INT8_GROUP, INT8_GROUP_LEN, LANE_LIMIT, MAX_INPUTS,
    MAX_LAYERS, MAX_NAME_LEN, MAX_SCRATCH, MAX_STATE_DIM, MAX_WIDTH,
};
use crate::kernel::{input_map, short_layer, sigma_of, split_word, Net2x16};
use crate::verdict::{logit_f64, logit_scale_ok, threshold_int_of, threshold_logit, VerdictInfo};

/// Takes one state name (at most [`MAX_NAME_LEN`] bytes).
fn name(r: &mut Reader<'_>) -> Result<(), ModelError> {
    let s: &str = r.take()?;
    if s.len() > MAX_NAME_LEN {
        return Err(ModelError::LimitsExceeded);
    }
    Ok(())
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
                    // A group's words are, per input i, W₀₁(i) then W₂₃(i): channel pair k/2 has every
                    // second word from word k/2 on, one per input.
                    for (i, w) in rows.iter().skip(k / 2).step_by(2).enumerate() {
                        let (w0, w1) = split_word(i32::from_le_bytes(*w));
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
        let mut r = Reader::new(body, HEADER_LEN);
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
            let map = input_map(f32_at(ms, 0), f32_at(ms, 4), f32_at(lh, 0), f32_at(lh, 4))
                .map_err(|_| ModelError::Malformed)?;
            let same = |x: f32, y: f32| x.to_bits() == y.to_bits();
            if !(same(map.a, f32_at(ab, 0)) && same(map.b, f32_at(ab, 4))) {
                return Err(ModelError::Malformed);
            }
        }
        let logit_scale: f32 = r.take()?;
        match kind {
            ModelKind::Int8 if !logit_scale_ok(logit_scale) => return Err(ModelError::Malformed),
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
            let weights = r.aligned_bytes_exact(kind.weights_len(in_dim, out_dim, last))?;
            let channels = r.aligned_bytes_exact(kind.channels_len(out_dim, last))?;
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
                    if !last && round_up_to_group(in_dim) + round_up_to_group(out_dim) > MAX_SCRATCH
                    {
                        return Err(ModelError::LimitsExceeded);
                    }
                }
            }
            // Scratch layout, in groups of 4 slots: a layer whose inputs are at the front writes its
            // outputs to the last ⌈out⌉₄ slots; one whose inputs are at the back (at `back`) writes
            // them to the front. `⌈in⌉₄ + ⌈out⌉₄ ≤ 64` (checked above) keeps the two apart.
            let m4 = round_up_to_group(out_dim);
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
                sigma: sigma_of(slope),
                split,
                out_front,
                x_off,
                pairs: in_dim.div_ceil(2),
                bias,
            };
            in_dim = out_dim;
        }
        if kind == ModelKind::Int8 && round_up_to_group(n_in) > MAX_SCRATCH {
            return Err(ModelError::LimitsExceeded);
        }

        let threshold: f32 = r.take()?;
        if !(threshold > 0.0 && threshold < 1.0) {
            return Err(ModelError::Malformed);
        }
        let threshold_int: i32 = r.take()?;
        let logit_error_bound: f32 = r.take()?;
        match kind {
            ModelKind::Int8 => {
                // Exact: T is recomputed as the encoder computed it, in f64, and must be equal.
                if threshold_int_of(threshold, logit_scale) != Some(threshold_int) {
                    return Err(ModelError::Malformed);
                }
                let lambda = logit_f64(threshold);
                // B is a claim of the encoder about the float model, which the file does not hold;
                // what can be checked is that it is finite and at least the term the encoder always
                // adds (10⁻⁶·(1 + |λ|)).
                if !(logit_error_bound.is_finite()
                    && logit_error_bound as f64 >= 1e-6 * (1.0 + libm::fabs(lambda)))
                {
                    return Err(ModelError::Malformed);
                }
            }
            ModelKind::F32 => {
                if threshold_int != 0 || logit_error_bound != 0.0 {
                    return Err(ModelError::Malformed);
                }
            }
        }
        // The f32 path decides with it; the int8 path with `threshold_int`, the same verdict.
        let logit_threshold = threshold_logit(threshold);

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
        if !is_ratio(float_iou) || !is_ratio(quant_iou) || !is_ratio(agreement) {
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
            net_2x16: net_2x16(kind, &layers, layer_count, inputs, input_quant),
        })
    }
}

/// The fixed-size views of an int8 network of the point robots' shape (≤ 2 inputs → 16 → 16 → 1)
/// for [`kernel::net_2x16`](crate::kernel::net_2x16), or `None` for any other network.
fn net_2x16<'a>(
    kind: ModelKind,
    layers: &[LayerView<'a>; MAX_LAYERS],
    layer_count: usize,
    inputs: &[u8],
    input_quant: &[u8],
) -> Option<Net2x16<'a>> {
    let [l1, l2, out, ..] = layers;
    let shape = (l1.in_dim, l1.out_dim, l2.in_dim, l2.out_dim, out.in_dim);
    if kind != ModelKind::Int8 || layer_count != 3 || !matches!(shape, (1 | 2, 16, 16, 16, 16)) {
        return None;
    }
    let (coeffs, _) = input_quant.as_chunks::<8>();
    // A second input past the model's quantises to 0 (`s·0 + 1024.5`; its weights are 0 anyway).
    let input = |j: usize| match (inputs.get(j), coeffs.get(j)) {
        (Some(&idx), Some(ab)) => (idx, f32_at(ab, 0), f32_at(ab, 4)),
        _ => (0, 0.0, 1024.5),
    };
    // Words in place: the sections start at multiples of 4 in the file (format v5), so they are
    // 4-aligned when the file is; otherwise the general layer loop reads the bytes (same verdict).
    let blocks = |b: &'a [u8]| bytemuck::try_cast_slice::<u8, [u32; 4]>(b).ok();
    let records = |b: &'a [u8]| bytemuck::try_cast_slice::<u8, [u32; 8]>(b).ok();
    let (r1, r2) = (
        records(l1.channels)?.first_chunk::<4>()?,
        records(l2.channels)?.first_chunk::<4>()?,
    );
    Some(Net2x16 {
        inputs: [input(0), input(1)],
        l1: (blocks(l1.weights)?.first_chunk::<4>()?, r1, l1.sigma),
        l2: (blocks(l2.weights)?.first_chunk::<32>()?, r2, l2.sigma),
        out: (out.weights.first_chunk::<16>()?, out.bias),
        // Only ARMv6-M requantises with the short forms: elsewhere they are not looked for.
        short: cfg!(all(target_arch = "arm", not(target_has_atomic = "32")))
            .then(|| Some([short_layer(r1, l1.sigma)?, short_layer(r2, l2.sigma)?]))
            .flatten(),
    })
}
