//! Fuzzes the signed loader `ConstraintModel::from_signed_bytes` (signature trailer, Ed25519
//! verification, then the model), and evaluates a model that loads.
//!
//! The first byte selects what is done with the rest:
//! - bit 0 set: the rest is wrapped as a *body* in a valid header and CRC;
//! - bit 1 set: the (framed or raw) bytes are signed with the fuzz test key, so that the fuzzer reaches
//!   body validation through the signed path (a signed file must load exactly when `from_bytes` loads
//!   its model part);
//! - bit 2 set (with bit 1): one byte of the signed file is then changed (position and xor from the
//!   input), which must be refused.
//! Otherwise the bytes go to `from_signed_bytes` as they are (arbitrary trailers, keys' signatures).
#![no_main]

use ed25519_dalek::{Signer, SigningKey};
use libfuzzer_sys::fuzz_target;
use pucl_core::format::{crc32, FORMAT_VERSION, MAGIC};
use pucl_core::signed::signing_message;
use pucl_core::{ConstraintModel, ModelError};

/// A TEST KEY, public: for fuzzing only.
const SEED: [u8; 32] = *b"pucl-core fuzz:  NOT A REAL KEY!";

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

fn sign(model: &[u8], key: &SigningKey) -> Vec<u8> {
    let mut msg = vec![0u8; model.len() + 8];
    let n = signing_message(model, 3, &mut msg).expect("buffer is large enough");
    msg.truncate(n);
    let sig = key.sign(&msg);
    msg.extend_from_slice(&sig.to_bytes());
    msg
}

fn exercise(model: &ConstraintModel<'_>, seed: &[u8]) {
    let n = model.state_dim();
    let mut state = vec![0.0f32; n];
    for round in 0..4u32 {
        for (k, v) in state.iter_mut().enumerate() {
            let b = seed.get((k + round as usize * 7) % seed.len().max(1)).copied().unwrap_or(0);
            *v = (b as f32 - 128.0) * (1.0 + round as f32 * 10.0);
        }
        let verdict = model.is_feasible(&state);
        assert_eq!(verdict, model.check(&state).unwrap_or(false));
        match model.feasibility(&state) {
            Ok(z) => assert!((0.0..=1.0).contains(&z), "{z}"),
            Err(_) => assert!(!verdict),
        }
        let _ = model.logit(&state);
        let _ = model.accumulator(&state);
    }
}

fuzz_target!(|data: &[u8]| {
    let key = SigningKey::from_bytes(&SEED);
    let pk = key.verifying_key().to_bytes();
    let Some((&flag, rest)) = data.split_first() else {
        assert!(ConstraintModel::from_signed_bytes(data, &pk).is_err());
        return;
    };
    let file = if flag & 1 == 1 { framed(rest) } else { rest.to_vec() };
    if flag & 2 == 0 {
        if let Ok(m) = ConstraintModel::from_signed_bytes(&file, &pk) {
            // Only a file signed with the key can load: the fuzzer cannot forge Ed25519.
            exercise(&m, rest);
        }
        return;
    }
    let signed = sign(&file, &key);
    let plain = ConstraintModel::from_bytes(&file);
    let got = ConstraintModel::from_signed_bytes(&signed, &pk);
    match (&plain, &got) {
        (Ok(_), Ok(m)) => exercise(m, rest),
        (Err(_), Err(_)) => {}
        _ => panic!("from_bytes {:?} but from_signed_bytes {:?}", plain.as_ref().err(), got.as_ref().err()),
    }
    if flag & 4 != 0 && !signed.is_empty() {
        let pos = rest.first().map_or(0, |&b| b as usize * 251 + rest.len()) % signed.len();
        let x = rest.get(1).copied().filter(|&x| x != 0).unwrap_or(1);
        let mut bad = signed.clone();
        bad[pos] ^= x;
        let r = ConstraintModel::from_signed_bytes(&bad, &pk);
        assert!(r.is_err(), "a changed signed file was accepted (byte {pos} ^ {x:#x})");
        if pos >= file.len() && plain.is_ok() {
            assert_eq!(r.err(), Some(ModelError::BadSignature));
        }
    }
});
