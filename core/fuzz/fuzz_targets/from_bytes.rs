//! Fuzzes `ConstraintModel::from_bytes` and, when a model loads, evaluates it on a few states.
//!
//! If the first byte is odd, the remaining bytes are wrapped as a *body* in a valid header and CRC, so
//! that the fuzzer exercises body validation instead of being stopped by the checksum.
#![no_main]

use libfuzzer_sys::fuzz_target;
use pucl_core::format::{crc32, FORMAT_VERSION, MAGIC};
use pucl_core::ConstraintModel;

fn framed(body: &[u8]) -> Vec<u8> {
    let mut v = Vec::with_capacity(body.len() + 14);
    v.extend_from_slice(&MAGIC);
    v.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    v.extend_from_slice(&(body.len() as u32).to_le_bytes());
    v.extend_from_slice(body);
    let crc = crc32(&v);
    v.extend_from_slice(&crc.to_le_bytes());
    v
}

fn exercise(bytes: &[u8], seed: &[u8]) {
    let Ok(model) = ConstraintModel::from_bytes(bytes) else { return };
    let n = model.state_dim();
    let mut state = vec![0.0f32; n];
    for round in 0..4u32 {
        for (k, v) in state.iter_mut().enumerate() {
            let b = seed.get((k + round as usize * 7) % seed.len().max(1)).copied().unwrap_or(0);
            *v = (b as f32 - 128.0) * (1.0 + round as f32 * 10.0);
        }
        let verdict = model.is_feasible(&state);
        assert_eq!(verdict, model.check(&state).unwrap_or(false));
        // Never NaN: a probability in [0, 1], or (f32 models) an overflow, which is infeasible.
        match model.feasibility(&state) {
            Ok(z) => assert!((0.0..=1.0).contains(&z), "{z}"),
            Err(e) => assert!(e == pucl_core::StateError::Overflow && !verdict, "{e:?}"),
        }
        let _ = model.logit(&state);
        let _ = model.accumulator(&state);
        let _ = model.in_calibrated_range(&state);
    }
    assert!(!model.is_feasible(&state[..n - 1]));
    state[0] = f32::NAN;
    assert!(!model.is_feasible(&state));
    let _ = model.state_names().count();
    let _ = (model.env(), model.seed(), model.float_iou(), model.layer_shape(0), model.input_range(0));
    // A loaded verdict record (format v4) is one the format admits.
    assert!(model.verdict().is_valid(), "{:?}", model.verdict());
}

fuzz_target!(|data: &[u8]| {
    match data.split_first() {
        Some((flag, rest)) if flag & 1 == 1 => {
            let file = framed(rest);
            exercise(&file, rest);
        }
        _ => exercise(data, data),
    }
});
