//! Signed models: a signed file loads, every single-bit flip of it is refused, unsigned and wrongly
//! signed files are refused, and the rollback counter is enforced when asked.

mod common;

use common::circle;
use common::random_mlp::RandomMlp;
use common::signed::{patch_output_bias, public_key, sign, test_key};
use ed25519_dalek::SigningKey;
use pucl_core::signed::{verify, SIGNED_TRAILER_LEN};
use pucl_core::{ConstraintModel, ModelError};

#[test]
fn a_signed_model_loads_and_says_the_same() {
    let key = test_key();
    let pk = public_key(&key);
    for file in [circle::encode_int8(), circle::encode_f32()] {
        let signed = sign(&file, 7, &key);
        assert_eq!(signed.len(), file.len() + SIGNED_TRAILER_LEN);
        let m = ConstraintModel::from_signed_bytes(&signed, &pk).unwrap();
        let plain = ConstraintModel::from_bytes(&file).unwrap();
        for x in [-8.0f32, -5.0, 0.0, 5.9, 6.0, 100.0] {
            assert_eq!(
                m.is_feasible(&[x, 1.0, 0.0]),
                plain.is_feasible(&[x, 1.0, 0.0])
            );
        }
        let v = verify(&signed, &pk).unwrap();
        assert_eq!((v.model, v.counter), (&file[..], 7));
        // The unsigned loader does not take a signed file (the trailer is not part of a .pucl file).
        assert_eq!(
            ConstraintModel::from_bytes(&signed).err(),
            Some(ModelError::TrailingBytes)
        );
    }
}

/// Every single-bit flip of a signed file (header, body, CRC, trailer magic, counter, signature) is
/// refused by `from_signed_bytes`.
#[test]
fn every_single_bit_flip_of_a_signed_file_is_refused() {
    let key = test_key();
    let pk = public_key(&key);
    let mlp = RandomMlp::new(3, 2, &[4], 0.1, 0.5);
    let (int8, _) = mlp.encode(&mlp.calibration(1, 20));
    let mut flips = 0;
    for file in [circle::encode_int8(), int8] {
        let signed = sign(&file, 1, &key);
        assert!(ConstraintModel::from_signed_bytes(&signed, &pk).is_ok());
        let mut bad = signed.clone();
        for i in 0..signed.len() * 8 {
            bad[i / 8] ^= 1 << (i % 8);
            let r = ConstraintModel::from_signed_bytes(&bad, &pk);
            assert!(r.is_err(), "flip of bit {i} accepted");
            // Inside the signed part a flip is a CRC, frame or signature error; in the trailer, a
            // signature error.
            if i / 8 >= file.len() {
                assert_eq!(r.err(), Some(ModelError::BadSignature), "bit {i}");
            }
            bad[i / 8] ^= 1 << (i % 8);
            flips += 1;
        }
    }
    eprintln!("signed files: {flips} single-bit flips, all refused");
    assert!(flips > 4000);
}

#[test]
fn unsigned_wrongly_signed_and_truncated_files_are_refused() {
    let key = test_key();
    let pk = public_key(&key);
    let file = circle::encode_int8();
    assert_eq!(
        ConstraintModel::from_signed_bytes(&file, &pk).err(),
        Some(ModelError::Unsigned)
    );
    let other = SigningKey::from_bytes(&[7u8; 32]);
    let wrong = sign(&file, 1, &other);
    assert_eq!(
        ConstraintModel::from_signed_bytes(&wrong, &pk).err(),
        Some(ModelError::BadSignature)
    );
    assert!(ConstraintModel::from_signed_bytes(&wrong, &public_key(&other)).is_ok());
    let signed = sign(&file, 1, &key);
    for n in 0..signed.len() {
        assert!(
            ConstraintModel::from_signed_bytes(&signed[..n], &pk).is_err(),
            "truncated to {n}"
        );
    }
    let mut longer = signed.clone();
    longer.push(0);
    assert_eq!(
        ConstraintModel::from_signed_bytes(&longer, &pk).err(),
        Some(ModelError::BadSignature)
    );
    // Not a valid public key (not a curve point) or the all-zero (small-order) key.
    let mut bad_key = [0xFFu8; 32];
    bad_key[31] = 0x7F;
    assert_eq!(
        ConstraintModel::from_signed_bytes(&signed, &bad_key).err(),
        Some(ModelError::BadSignature)
    );
    assert_eq!(
        ConstraintModel::from_signed_bytes(&signed, &[0u8; 32]).err(),
        Some(ModelError::BadSignature)
    );
    // A signature moved to another model does not verify.
    let f32_file = circle::encode_f32();
    let mut moved = f32_file.clone();
    moved.extend_from_slice(&signed[file.len()..]);
    assert_eq!(
        ConstraintModel::from_signed_bytes(&moved, &pk).err(),
        Some(ModelError::BadSignature)
    );
}

/// Issue 13 item 7: the patched golden model with a recomputed CRC loads with `from_bytes` but is refused
/// with the signature of the original, and re-signing needs the secret key.
#[test]
fn a_tampered_model_with_a_recomputed_crc_is_refused() {
    let key = test_key();
    let pk = public_key(&key);
    let file = circle::encode_int8();
    let signed = sign(&file, 1, &key);
    let patched = patch_output_bias(&file);
    assert!(ConstraintModel::from_bytes(&patched)
        .unwrap()
        .is_feasible(&[100.0, 0.0, 0.0]));
    let mut forged = patched.clone();
    forged.extend_from_slice(&signed[file.len()..]);
    assert_eq!(
        ConstraintModel::from_signed_bytes(&forged, &pk).err(),
        Some(ModelError::BadSignature)
    );
}

#[test]
fn the_rollback_counter_is_signed_and_enforced() {
    let key = test_key();
    let pk = public_key(&key);
    let file = circle::encode_int8();
    let v5 = sign(&file, 5, &key);
    assert_eq!(
        ConstraintModel::from_signed_bytes_at_least(&v5, &pk, 5)
            .unwrap()
            .1,
        5
    );
    assert_eq!(
        ConstraintModel::from_signed_bytes_at_least(&v5, &pk, 6).err(),
        Some(ModelError::RolledBack)
    );
    // Raising the counter by hand breaks the signature.
    let mut raised = v5.clone();
    raised[file.len() + 4] = 9;
    assert_eq!(
        ConstraintModel::from_signed_bytes_at_least(&raised, &pk, 6).err(),
        Some(ModelError::BadSignature)
    );
}
