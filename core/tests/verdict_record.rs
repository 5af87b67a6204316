//! The verdict record (format v4, fields 19–22): validated on load and by the encoders, read back bit for
//! bit, and the same bytes as the independent reference writes.

mod common;

use common::circle;
use common::files::{body, frame};
use common::reference::Verdict;
use proptest::prelude::*;
use pucl_core::{
    encode_f32, encode_int8, encoded_len_bound, ConstraintModel, Metadata, ModelError, VerdictInfo,
};

/// `body` with its verdict record (the last 13 bytes of a plain file) replaced by `record`.
fn with_record(file: &[u8], record: &[u8]) -> Vec<u8> {
    let b = body(file);
    let mut v = b[..b.len() - 13].to_vec();
    v.extend_from_slice(record);
    frame(&v)
}

#[test]
fn verdict_records_are_validated_on_load() {
    let file = circle::encode_int8();
    assert_eq!(
        ConstraintModel::from_bytes(&with_record(&file, &Verdict::PLAIN.bytes())).map(|_| ()),
        Ok(())
    );
    let ens = |members: u64, c: f32, h: f32, s: f32| Verdict {
        members,
        calibration: c,
        held_out_feasible: h,
        spread: s,
    };
    let nan = f32::NAN;
    for (v, ok) in [
        (ens(5, 0.95, 0.962, 0.031), true),
        (ens(1024, 1.0, 1.0, 0.0), true),
        (ens(1, nan, nan, nan), true),
        (ens(1025, 0.95, 0.96, 0.03), false),
        (ens(65535, nan, nan, nan), false),
        (ens(65536, nan, nan, nan), false), // not a u16: does not decode
        (ens(1 << 35, nan, nan, nan), false),
        (ens(0, 0.95, nan, nan), false),
        (ens(0, nan, 0.5, nan), false),
        (ens(0, nan, nan, 0.0), false),
        (ens(3, 0.0, 0.5, 0.5), false),
        (ens(3, -0.0, 0.5, 0.5), false),
        (ens(3, 1.0 + f32::EPSILON, 0.5, 0.5), false),
        (ens(3, 0.9, -1e-45, 0.5), false),
        (ens(3, 0.9, 0.5, 1.5), false),
        (ens(3, f32::INFINITY, 0.5, 0.5), false),
        (ens(3, 0.9, f32::NEG_INFINITY, 0.5), false),
        (ens(3, 0.9, 0.5, f32::INFINITY), false),
    ] {
        assert_eq!(v.valid(), ok, "{v:?}");
        let crafted = with_record(&file, &v.bytes());
        let r = ConstraintModel::from_bytes(&crafted);
        assert_eq!(
            r.as_ref().err().copied(),
            (!ok).then_some(ModelError::Malformed),
            "{v:?}"
        );
    }
    // A non-minimal but decodable varint for `members` is what postcard reads (as for every varint).
    let mut rec = vec![0x85, 0x00];
    rec.extend_from_slice(&Verdict::PLAIN.bytes()[1..]);
    assert!(ConstraintModel::from_bytes(&with_record(&file, &rec)).is_ok());
}

/// An f32 for the verdict fields: the special values around the limits, or any bit pattern.
fn verdict_f32() -> impl Strategy<Value = f32> {
    prop_oneof![
        3 => Just(f32::NAN),
        1 => Just(f32::from_bits(0xFFC0_0001)), // another NaN
        2 => prop::sample::select(vec![
            0.0f32,
            -0.0,
            1.0,
            1.0 + f32::EPSILON,
            1.0 - f32::EPSILON / 2.0,
            f32::MIN_POSITIVE,
            1e-45,
            -1e-45,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::MAX,
            -1.0,
        ]),
        4 => 0.0f32..=1.0,
        2 => -0.5f32..1.5,
        1 => any::<u32>().prop_map(f32::from_bits),
    ]
}

/// `members` for the verdict record: plain, ensembles up to the limit, and over it.
fn verdict_members() -> impl Strategy<Value = u16> {
    prop_oneof![
        3 => Just(0u16),
        4 => 1u16..=1024,
        1 => prop::sample::select(vec![1u16, 1024, 1025]),
        1 => 1025u16..=u16::MAX,
    ]
}

/// The plain circle files, encoded once.
static PLAIN_FILES: std::sync::LazyLock<[Vec<u8>; 2]> =
    std::sync::LazyLock::new(|| [circle::encode_f32(), circle::encode_int8()]);

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1000))]

    /// Valid and invalid verdict records: the encoders accept exactly those FORMAT.md admits (the
    /// independent predicate of `common/reference.rs`), the loader reads them back bit for bit, and a
    /// hand-written file (the reference's bytes) loads exactly when the record is valid.
    #[test]
    fn verdict_records_round_trip_or_are_rejected(
        members in verdict_members(),
        calibration in verdict_f32(),
        held_out_feasible in verdict_f32(),
        spread in verdict_f32(),
        int8 in any::<bool>(),
    ) {
        let verdict = VerdictInfo { members, calibration, held_out_feasible, spread };
        let reference = Verdict {
            members: u64::from(members),
            calibration,
            held_out_feasible,
            spread,
        };
        let valid = reference.valid();
        prop_assert_eq!(verdict.is_valid(), valid);
        let meta = Metadata { verdict, ..circle::meta() };
        let spec = circle::spec();
        let mut buf = vec![0u8; encoded_len_bound(&spec, &meta)];
        let encoded = if int8 {
            encode_int8(&spec, circle::calibration(), &meta, &mut buf)
        } else {
            encode_f32(&spec, &meta, &mut buf)
        };
        let crafted = with_record(&PLAIN_FILES[usize::from(int8)], &reference.bytes());
        let loaded = ConstraintModel::from_bytes(&crafted);
        if valid {
            let n = encoded.unwrap();
            prop_assert_eq!(&buf[..n], &crafted[..], "encoder bytes = the reference's bytes");
            let v = loaded.unwrap().verdict();
            prop_assert_eq!(
                (v.members, v.calibration.to_bits(), v.held_out_feasible.to_bits(), v.spread.to_bits()),
                (members, calibration.to_bits(), held_out_feasible.to_bits(), spread.to_bits())
            );
        } else {
            prop_assert_eq!(encoded, Err(ModelError::InvalidSpec));
            prop_assert_eq!(loaded.err(), Some(ModelError::Malformed));
        }
    }
}
