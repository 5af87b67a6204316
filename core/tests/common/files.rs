//! Files and framing for the format tests: re-framing a body, the sample files, exercising a model.

use super::circle;
use super::random_mlp::RandomMlp;
use pucl_core::format::{crc32, FORMAT_VERSION, HEADER_LEN, MAGIC};
use pucl_core::{ConstraintModel, ModelKind, StateError};

/// `body` framed as a `.pucl` file: header (current version) and a valid CRC.
pub fn frame(body: &[u8]) -> Vec<u8> {
    let mut v = MAGIC.to_vec();
    v.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    v.extend_from_slice(&(body.len() as u32).to_le_bytes());
    v.extend_from_slice(body);
    let crc = crc32(&v);
    v.extend_from_slice(&crc.to_le_bytes());
    v
}

/// The body of a framed file.
pub fn body(file: &[u8]) -> &[u8] {
    &file[HEADER_LEN..file.len() - 4]
}

/// One postcard varint at `b[*i..]`.
fn varint_at(b: &[u8], i: &mut usize) -> usize {
    let (mut v, mut shift) = (0usize, 0);
    loop {
        let c = b[*i];
        *i += 1;
        v |= usize::from(c & 0x7F) << shift;
        shift += 7;
        if c < 0x80 {
            return v;
        }
    }
}

/// The format-4 file of a format-5 file: every layer's two pads removed (each must be the one that
/// aligns the section after it, and zero), version 4, length and CRC rewritten.
pub fn format_4_of(file: &[u8]) -> Vec<u8> {
    let body = &file[HEADER_LEN..file.len() - 4];
    let (mut out, mut i) = (Vec::new(), 0usize);
    let copy_to = |out: &mut Vec<u8>, i: &mut usize, j: usize| {
        out.extend_from_slice(&body[*i..j]);
        *i = j;
    };
    copy_to(&mut out, &mut i, 1); // kind
    let mut j = i;
    varint_at(body, &mut j); // state_dim
    copy_to(&mut out, &mut i, j);
    for _ in 0..4 {
        // inputs, normalisation, input_range, input_quant
        let mut j = i;
        let n = varint_at(body, &mut j);
        copy_to(&mut out, &mut i, j + n);
    }
    let j = i + 4;
    copy_to(&mut out, &mut i, j); // logit_scale
    let mut j = i;
    let layers = varint_at(body, &mut j);
    copy_to(&mut out, &mut i, j);
    for _ in 0..layers {
        let mut j = i;
        varint_at(body, &mut j); // out_dim
        let tag = varint_at(body, &mut j);
        copy_to(&mut out, &mut i, j + if tag == 1 { 4 } else { 0 });
        for _ in 0..2 {
            let pad = varint_at(body, &mut i);
            assert!(pad < 4 && body[i..i + pad].iter().all(|&b| b == 0));
            i += pad;
            let mut j = i;
            let n = varint_at(body, &mut j);
            assert_eq!((HEADER_LEN + j) % 4, 0, "a section is not 4-aligned");
            copy_to(&mut out, &mut i, j + n);
        }
        let j = i + 1;
        copy_to(&mut out, &mut i, j); // shift
    }
    copy_to(&mut out, &mut i, body.len());
    let mut f = b"PUCL".to_vec();
    f.extend_from_slice(&4u16.to_le_bytes());
    f.extend_from_slice(&(out.len() as u32).to_le_bytes());
    f.extend_from_slice(&out);
    let crc = crc32(&f);
    f.extend_from_slice(&crc.to_le_bytes());
    f
}

/// Evaluates `m` on a few extreme states and checks that every answer is consistent (and that nothing
/// panics); a state of the wrong length is infeasible.
pub fn exercise(m: &ConstraintModel<'_>) {
    let n = m.state_dim();
    for v in [-1e30f32, -3.0, 0.0, 0.5, 7.0, 1e30] {
        let s = vec![v; n];
        let verdict = m.is_feasible(&s);
        match m.check(&s) {
            Ok(v) => {
                assert_eq!(v, verdict);
                let z = m.feasibility(&s).unwrap();
                assert!((0.0..=1.0).contains(&z), "{z}");
            }
            // Only f32 models can overflow; the state is then infeasible and has no probability.
            Err(e) => {
                assert_eq!((e, m.kind()), (StateError::Overflow, ModelKind::F32));
                assert!(!verdict);
                assert_eq!(m.feasibility(&s), Err(StateError::Overflow));
            }
        }
    }
    assert!(!m.is_feasible(&vec![0.0; n + 1]));
}

/// Four small valid files: the hand-made circle model (int8, f32) and a random 3→4→3→1 MLP (int8, f32).
pub fn sample_files() -> Vec<Vec<u8>> {
    let mlp = RandomMlp::new(5, 3, &[4, 3], 0.1, 0.4);
    let (a, b) = mlp.encode(&mlp.calibration(1, 50));
    vec![circle::encode_int8(), circle::encode_f32(), a, b]
}
