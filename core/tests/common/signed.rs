//! Signing helpers for the tests (a fixed *test* key; real keys come from `pucl keygen`).
#![allow(dead_code)]

use ed25519_dalek::{Signer, SigningKey};
use pucl_core::signed::signing_message;
use pucl_core::ConstraintModel;

/// The secret seed of the tests' signing key. A TEST KEY: public in this repository, never for a robot.
pub const TEST_SEED: [u8; 32] = *b"pucl-core tests: NOT A REAL KEY!";

pub fn test_key() -> SigningKey {
    SigningKey::from_bytes(&TEST_SEED)
}

pub fn public_key(k: &SigningKey) -> [u8; 32] {
    k.verifying_key().to_bytes()
}

/// `model ‖ "PSIG" ‖ counter ‖ signature`.
pub fn sign(model: &[u8], counter: u32, key: &SigningKey) -> Vec<u8> {
    let mut msg = vec![0u8; model.len() + 8];
    let n = signing_message(model, counter, &mut msg).unwrap();
    msg.truncate(n);
    let sig = key.sign(&msg);
    msg.extend_from_slice(&sig.to_bytes());
    msg
}

/// The golden Point-Circle model with its output bias raised as far as the lane limit allows, and the
/// CRC recomputed (issue 13, item 7): a file that loads and calls x = 100 feasible.
pub fn patch_output_bias(file: &[u8]) -> Vec<u8> {
    let m = ConstraintModel::from_bytes(file).unwrap();
    let last = m.layer(m.layer_count() - 1).unwrap();
    let bias = match last.channel(0).unwrap() {
        pucl_core::Channel::Int8 { bias, .. } => bias,
        _ => panic!("int8 model expected"),
    };
    let sum: i64 = (0..last.in_dim())
        .map(|i| last.stored_weight(0, i).unwrap().abs() as i64)
        .sum();
    let new = ((1i64 << 23) - 1 - 1024 * sum) as i32;
    // The output layer's channels: a 4-byte `bytes` value (length 4, the bias) followed by shift 0.
    let mut pat = vec![4u8];
    pat.extend_from_slice(&bias.to_le_bytes());
    pat.push(0);
    let at = file
        .windows(pat.len())
        .rposition(|w| w == pat)
        .expect("output bias in the body");
    let mut out = file.to_vec();
    out[at + 1..at + 5].copy_from_slice(&new.to_le_bytes());
    let n = out.len() - 4;
    let crc = pucl_core::format::crc32(&out[..n]);
    out[n..].copy_from_slice(&crc.to_le_bytes());
    out
}
