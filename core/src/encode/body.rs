//! The parts of a `.pucl` body both encoders write around the layers (head and tail, `FORMAT.md`), the
//! buffer size bound, and the f32 encoder.

use super::spec::{FloatModelSpec, Metadata};
use crate::format::{
    finish_frame, ModelError, ModelKind, Writer, ALIGN, HEADER_LEN, INT8_GROUP, INT8_GROUP_LEN,
    MAX_INPUTS, TRAILER_LEN,
};

/// A buffer size that is always sufficient for [`encode_f32`] or [`encode_int8`](crate::encode_int8) of
/// `spec` with `meta`.
pub fn encoded_len_bound(spec: &FloatModelSpec<'_>, meta: &Metadata<'_>) -> usize {
    let n_in = spec.inputs.len();
    let mut n = HEADER_LEN + TRAILER_LEN + 64 + 3 * 5 + n_in * (1 + 24);
    for l in spec.layers {
        let g = l.out_dim.div_ceil(INT8_GROUP);
        n += 32
            // The two pads of a layer: a length byte and fewer than ALIGN zeros each.
            + 2 * ALIGN
            + (l.in_dim * l.out_dim * 4).max(g * (l.in_dim + 1) * 8)
            + (g * INT8_GROUP_LEN).max(4 * l.out_dim);
    }
    // env, state name count, seed, three ratios, the verdict record (members varint, three f32).
    n += 5 + meta.env.len() + 5 + 10 + 12 + 3 + 12;
    n + meta.state_names.iter().map(|s| s.len() + 5).sum::<usize>()
}

/// Writes `n` f32 values `f(0) .. f(n − 1)` as one little-endian byte string.
fn put_f32s(w: &mut Writer<'_>, n: usize, f: impl Fn(usize) -> f32) -> Result<(), ModelError> {
    w.put_bytes_with(n * 4, f32s(f))
}

/// The fill of a byte string of f32 values `f(0), f(1), …` (little-endian), for either framing.
fn f32s(f: impl Fn(usize) -> f32) -> impl FnOnce(&mut [u8]) -> Result<(), ModelError> {
    move |region| {
        for (k, c) in region.chunks_exact_mut(4).enumerate() {
            c.copy_from_slice(&f(k).to_le_bytes());
        }
        Ok(())
    }
}

/// Writes the body's head: kind, state dimension, inputs, normalisation, calibrated ranges, input
/// quantisation maps, logit scale and the layer count (`FORMAT.md`, fields 1–8).
pub(super) fn put_head(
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

/// Writes the body's tail: threshold, integer threshold, error bound, metadata and the verdict record.
pub(super) fn put_tail(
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
        w.put_aligned_bytes_with(
            l.in_dim * l.out_dim * 4,
            f32s(|k| l.weight(k / l.in_dim, k % l.in_dim)),
        )?;
        w.put_aligned_bytes_with(l.out_dim * 4, f32s(|o| l.bias(o)))?;
        w.put(&0u8)?;
    }
    put_tail(&mut w, spec, 0, 0.0, meta)?;
    let body_len = w.pos() - HEADER_LEN;
    finish_frame(out, body_len)
}
