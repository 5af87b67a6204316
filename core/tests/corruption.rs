//! Robustness: bit flips, truncations, mutated bodies and random bytes are rejected, or load and then
//! evaluate without panicking.

mod common;

use common::circle;
use common::files::{body, exercise, frame, sample_files};
use proptest::prelude::*;
use pucl_core::format::HEADER_LEN;
use pucl_core::{ConstraintModel, ModelError};

#[test]
fn every_single_bit_flip_is_rejected() {
    for file in sample_files() {
        ConstraintModel::from_bytes(&file).unwrap();
        let mut f = file.clone();
        for byte in 0..f.len() {
            for bit in 0..8 {
                f[byte] ^= 1 << bit;
                let err = ConstraintModel::from_bytes(&f).err();
                assert!(err.is_some(), "flip of bit {bit} of byte {byte} accepted");
                if byte < 4 {
                    assert_eq!(err, Some(ModelError::BadMagic));
                } else if byte >= HEADER_LEN {
                    assert_eq!(err, Some(ModelError::ChecksumMismatch));
                }
                f[byte] ^= 1 << bit;
            }
        }
        assert_eq!(f, file);
    }
}

#[test]
fn every_truncation_and_extension_is_rejected() {
    for file in sample_files() {
        for len in 0..file.len() {
            let err = ConstraintModel::from_bytes(&file[..len]).err();
            assert_eq!(
                err,
                Some(ModelError::Truncated),
                "truncation to {len} bytes"
            );
        }
        let mut longer = file.clone();
        longer.push(0);
        assert_eq!(
            ConstraintModel::from_bytes(&longer).err(),
            Some(ModelError::TrailingBytes)
        );
    }
}

/// With a valid CRC, every single-byte change of the body either loads (and then evaluates without
/// panicking) or is rejected; the structural checks catch what the CRC no longer does.
#[test]
fn body_mutations_with_valid_crc_never_panic() {
    let mut rejected = 0;
    let mut total = 0;
    for file in sample_files() {
        let b = body(&file).to_vec();
        for pos in 0..b.len() {
            for v in [0u8, 1, 2, 0x7F, 0x80, 0xFF, b[pos] ^ 0x40] {
                let mut m = b.clone();
                m[pos] = v;
                let f = frame(&m);
                total += 1;
                match ConstraintModel::from_bytes(&f) {
                    Ok(model) => exercise(&model),
                    Err(e) => {
                        rejected += 1;
                        assert!(
                            matches!(e, ModelError::Malformed | ModelError::LimitsExceeded),
                            "{e:?}"
                        );
                    }
                }
            }
        }
        // Dropping or adding a body byte (re-framed) is rejected.
        assert!(ConstraintModel::from_bytes(&frame(&b[..b.len() - 1])).is_err());
        let mut extra = b.clone();
        extra.push(0);
        assert_eq!(
            ConstraintModel::from_bytes(&frame(&extra)).err(),
            Some(ModelError::Malformed)
        );
    }
    // Weight bytes accept any value, so only part of the mutations can be invalid.
    eprintln!("body mutations rejected by validation: {rejected}/{total}");
    assert!(
        rejected * 5 > total,
        "validation must catch structural mutations ({rejected}/{total})"
    );
}

#[test]
fn specific_body_fields_are_validated() {
    let file = circle::encode_int8();
    let b = body(&file).to_vec();
    let reject = |pos: usize, v: u8| {
        let mut m = b.clone();
        m[pos] = v;
        ConstraintModel::from_bytes(&frame(&m)).err()
    };
    assert_eq!(reject(0, 2), Some(ModelError::Malformed), "unknown kind");
    assert_eq!(reject(1, 0), Some(ModelError::Malformed), "state_dim 0");
    assert_eq!(
        reject(3, 3),
        Some(ModelError::Malformed),
        "input index 3 >= state_dim 3"
    );
    // f32 kind byte on an int8 body.
    assert!(reject(0, 1).is_some());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(4000))]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        let _ = ConstraintModel::from_bytes(&bytes);
        // The same bytes as a body behind a valid frame reach the body validation.
        if let Ok(m) = ConstraintModel::from_bytes(&frame(&bytes)) {
            exercise(&m);
        }
    }

    #[test]
    fn random_edits_of_valid_bodies_never_panic(
        which in 0usize..4,
        edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..6),
    ) {
        let file = &sample_files()[which];
        let mut b = body(file).to_vec();
        for (i, v) in edits {
            let k = i.index(b.len());
            b[k] = v;
        }
        if let Ok(m) = ConstraintModel::from_bytes(&frame(&b)) {
            exercise(&m);
        }
    }
}
