//! Format stability and robustness: golden bytes, round trips, bit flips, truncations, random bytes.

mod common;

use common::circle;
use common::random_mlp::RandomMlp;
use common::reference::Verdict;
use proptest::prelude::*;
use pucl_core::format::{crc32, FORMAT_VERSION, HEADER_LEN, MAGIC};
use pucl_core::{
    encode_f32, encode_int8, encoded_len_bound, Activation, ConstraintModel, FloatLayer,
    FloatModelSpec, Metadata, ModelError, ModelKind, StateError, VerdictInfo, WeightLayout,
};

fn frame(body: &[u8]) -> Vec<u8> {
    let mut v = MAGIC.to_vec();
    v.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    v.extend_from_slice(&(body.len() as u32).to_le_bytes());
    v.extend_from_slice(body);
    let crc = crc32(&v);
    v.extend_from_slice(&crc.to_le_bytes());
    v
}

fn body(file: &[u8]) -> &[u8] {
    &file[HEADER_LEN..file.len() - 4]
}

fn exercise(m: &ConstraintModel<'_>) {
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

fn sample_files() -> Vec<Vec<u8>> {
    let mlp = RandomMlp::new(5, 3, &[4, 3], 0.1, 0.4);
    let (a, b) = mlp.encode(&mlp.calibration(1, 50));
    vec![circle::encode_int8(), circle::encode_f32(), a, b]
}

#[test]
fn golden_bytes_are_stable() {
    for (path, now) in [
        (circle::INT8_PATH, circle::encode_int8()),
        (circle::F32_PATH, circle::encode_f32()),
    ] {
        let golden =
            std::fs::read(path).expect("golden file exists (cargo run --example make_test_models)");
        assert_eq!(
            golden, now,
            "{path}: the encoder output changed; a format change needs a new FORMAT_VERSION"
        );
        ConstraintModel::from_bytes(&golden).expect("golden file loads");
    }
    // The header of the golden file, spelled out.
    let g = std::fs::read(circle::INT8_PATH).unwrap();
    assert_eq!(&g[..6], b"PUCL\x04\x00");
    assert_eq!(
        u32::from_le_bytes(g[6..10].try_into().unwrap()) as usize,
        g.len() - 14
    );
    assert_eq!(g[10], 0, "kind int8");
    // The body ends with the plain verdict record (fields 19–22): members 0, three NaNs.
    assert_eq!(
        &g[g.len() - 4 - 13..g.len() - 4],
        &Verdict::PLAIN.bytes()[..],
        "plain verdict record"
    );
    assert_eq!(
        Verdict::PLAIN.bytes(),
        [0, 0, 0, 0xC0, 0x7F, 0, 0, 0xC0, 0x7F, 0, 0, 0xC0, 0x7F]
    );
}

#[test]
fn round_trip_of_fields() {
    let names = ["x", "y", "psi"];
    let meta = Metadata {
        env: "point-circle",
        state_names: &names,
        seed: 1 << 40,
        float_iou: 0.93,
        quant_iou: 0.91,
        agreement: 0.998,
        verdict: VerdictInfo {
            members: 5,
            calibration: 0.95,
            held_out_feasible: 0.962,
            spread: 0.031,
        },
    };
    let spec = circle::spec();
    let mut buf = vec![0u8; encoded_len_bound(&spec, &meta)];
    for kind in [ModelKind::Int8, ModelKind::F32] {
        let n = match kind {
            ModelKind::Int8 => encode_int8(&spec, circle::calibration(), &meta, &mut buf).unwrap(),
            _ => encode_f32(&spec, &meta, &mut buf).unwrap(),
        };
        let m = ConstraintModel::from_bytes(&buf[..n]).unwrap();
        assert_eq!(m.kind(), kind);
        assert_eq!(m.state_dim(), 3);
        assert_eq!(m.inputs(), &[0, 1]);
        assert_eq!(m.normalisation(0), Some((0.0, 1.0 / 13.0)));
        assert_eq!(m.normalisation(2), None);
        assert_eq!(m.threshold(), circle::D);
        assert!((m.logit_threshold() - (1.0f32 / 3.0).ln()).abs() < 1e-6);
        assert_eq!(m.layer_count(), 2);
        assert_eq!(
            m.layer_shape(0),
            Some((2, 2, Activation::LeakyRelu { slope: 0.1 }))
        );
        assert_eq!(m.layer_shape(1), Some((2, 1, Activation::Identity)));
        assert_eq!(m.layer_shape(2), None);
        assert_eq!(m.env(), "point-circle");
        assert_eq!(m.state_names().collect::<Vec<_>>(), names);
        assert_eq!(m.seed(), 1 << 40);
        assert_eq!(
            (m.float_iou(), m.quant_iou(), m.agreement()),
            (0.93, 0.91, 0.998)
        );
        assert_eq!(m.verdict(), meta.verdict);
        match kind {
            ModelKind::Int8 => {
                assert_eq!(m.input_range(0), Some((-13.0, 13.0)));
                assert_eq!(m.input_range(1), Some((-13.0, 13.0)));
                assert!(m.logit_error_bound().unwrap() > 0.0);
                assert!(m.threshold_int().is_some() && m.logit_scale().unwrap() > 0.0);
                assert!(m.input_scale().unwrap() > 0.0);
                assert!(m.in_calibrated_range(&[12.0, -13.0, 99.0]));
                assert!(!m.in_calibrated_range(&[13.5, 0.0, 0.0]));
            }
            _ => {
                assert_eq!(m.input_range(0), Some((f32::NEG_INFINITY, f32::INFINITY)));
                assert_eq!(
                    (
                        m.logit_error_bound(),
                        m.threshold_int(),
                        m.logit_scale(),
                        m.input_scale()
                    ),
                    (None, None, None, None)
                );
                assert!(m.in_calibrated_range(&[1e30, 0.0, 0.0]));
            }
        }
    }
    // Unknown figures are NaN; no state names is allowed.
    let n = encode_f32(&spec, &Metadata::new("", &[], 0), &mut buf).unwrap();
    let m = ConstraintModel::from_bytes(&buf[..n]).unwrap();
    assert!(m.float_iou().is_nan() && m.quant_iou().is_nan() && m.agreement().is_nan());
    assert_eq!(m.state_names().count(), 0);
    // ... and the verdict record is plain.
    let v = m.verdict();
    assert_eq!(v.members, 0);
    assert!(v.calibration.is_nan() && v.held_out_feasible.is_nan() && v.spread.is_nan());
    assert_eq!(Metadata::new("", &[], 0).verdict.members, 0);
    // Boundary values of an ensemble record, and an ensemble with unknown figures.
    for verdict in [
        VerdictInfo {
            members: 1024,
            calibration: 1.0,
            held_out_feasible: 0.0,
            spread: 1.0,
        },
        VerdictInfo {
            members: 1,
            calibration: f32::MIN_POSITIVE,
            held_out_feasible: 1.0,
            spread: 0.0,
        },
        VerdictInfo {
            members: 3,
            ..VerdictInfo::PLAIN
        },
    ] {
        let meta = Metadata {
            verdict,
            ..Metadata::new("", &[], 0)
        };
        let n = encode_int8(&spec, circle::calibration(), &meta, &mut buf).unwrap();
        let v = ConstraintModel::from_bytes(&buf[..n]).unwrap().verdict();
        assert_eq!(
            (
                v.members,
                v.calibration.to_bits(),
                v.held_out_feasible.to_bits(),
                v.spread.to_bits()
            ),
            (
                verdict.members,
                verdict.calibration.to_bits(),
                verdict.held_out_feasible.to_bits(),
                verdict.spread.to_bits()
            )
        );
    }
}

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

#[test]
fn wrong_version_and_magic() {
    let mut f = circle::encode_int8();
    for version in [1, 2, 3] {
        // Format versions 1 to 3 are not read any more.
        f[4] = version;
        assert_eq!(
            ConstraintModel::from_bytes(&f).err(),
            Some(ModelError::UnsupportedVersion)
        );
    }
    f[4] = 5;
    assert_eq!(
        ConstraintModel::from_bytes(&f).err(),
        Some(ModelError::UnsupportedVersion)
    );
    f[0] = b'X';
    assert_eq!(
        ConstraintModel::from_bytes(&f).err(),
        Some(ModelError::BadMagic)
    );
    assert_eq!(
        ModelError::UnsupportedVersion.to_string(),
        "unsupported .pucl format version"
    );
}

/// A version-3 file (the body without fields 19–22) is refused with `UnsupportedVersion`, also when it is
/// correctly framed and checksummed as version 3; behind a version-4 header its body is `Malformed`
/// (the verdict record is missing), as is a v4 body with part of the record or bytes after it.
#[test]
fn version_3_files_are_refused() {
    for file in sample_files() {
        let b = body(&file);
        let v3_body = &b[..b.len() - 13];
        let mut v3 = frame(v3_body);
        v3[4..6].copy_from_slice(&3u16.to_le_bytes());
        let n = v3.len() - 4;
        let crc = crc32(&v3[..n]);
        v3[n..].copy_from_slice(&crc.to_le_bytes());
        assert_eq!(
            ConstraintModel::from_bytes(&v3).err(),
            Some(ModelError::UnsupportedVersion)
        );
        assert_eq!(
            ConstraintModel::from_bytes(&frame(v3_body)).err(),
            Some(ModelError::Malformed)
        );
        for cut in 1..13 {
            assert_eq!(
                ConstraintModel::from_bytes(&frame(&b[..b.len() - cut])).err(),
                Some(ModelError::Malformed),
                "record cut by {cut} bytes"
            );
        }
    }
    // The shipped v3 golden file's successor: header version 4, 13 bytes longer than in v3.
    let g = std::fs::read(circle::INT8_PATH).unwrap();
    assert_eq!(g.len(), 188 + 13);
}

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

#[test]
fn encoder_rejects_bad_specs() {
    let spec = circle::spec();
    let meta = circle::meta();
    let mut buf = vec![0u8; 4096];
    let mut small = [0u8; 40];
    assert_eq!(
        encode_f32(&spec, &meta, &mut small),
        Err(ModelError::BufferTooSmall)
    );
    assert_eq!(
        encode_int8(&spec, circle::calibration(), &meta, &mut small),
        Err(ModelError::BufferTooSmall)
    );
    assert_eq!(
        encode_int8(&spec, Vec::<[f32; 3]>::new(), &meta, &mut buf),
        Err(ModelError::InvalidCalibration)
    );
    assert_eq!(
        encode_int8(&spec, [[0.0f32, 0.0]], &meta, &mut buf),
        Err(ModelError::InvalidCalibration)
    );
    assert_eq!(
        encode_int8(&spec, [[0.0f32, f32::NAN, 0.0]], &meta, &mut buf),
        Err(ModelError::InvalidCalibration)
    );

    let bad_threshold = FloatModelSpec {
        threshold: 1.0,
        ..spec
    };
    assert_eq!(
        encode_f32(&bad_threshold, &meta, &mut buf),
        Err(ModelError::InvalidSpec)
    );
    let bad_input = FloatModelSpec {
        inputs: &[0, 3],
        ..spec
    };
    assert_eq!(
        encode_f32(&bad_input, &meta, &mut buf),
        Err(ModelError::InvalidSpec)
    );
    let bad_scale = FloatModelSpec {
        scale: &[0.0, 1.0],
        ..spec
    };
    assert_eq!(
        encode_f32(&bad_scale, &meta, &mut buf),
        Err(ModelError::InvalidSpec)
    );
    // The output layer must be 1-wide and Identity; layers must chain.
    let l = circle::LAYERS;
    let relu_out = [
        l[0],
        FloatLayer {
            activation: Activation::LeakyRelu { slope: 0.0 },
            ..l[1]
        },
    ];
    assert_eq!(
        encode_f32(
            &FloatModelSpec {
                layers: &relu_out,
                ..spec
            },
            &meta,
            &mut buf
        ),
        Err(ModelError::InvalidSpec)
    );
    let unchained = [l[0], l[1], l[1]]; // 2→2, 2→1, then 2→1 fed by 1 output
    assert_eq!(
        encode_f32(
            &FloatModelSpec {
                layers: &unchained,
                ..spec
            },
            &meta,
            &mut buf
        ),
        Err(ModelError::InvalidSpec)
    );
    let nan_w = [
        FloatLayer {
            weights: &[f32::NAN, 0.0, 0.0, 0.0],
            ..l[0]
        },
        l[1],
    ];
    assert_eq!(
        encode_f32(
            &FloatModelSpec {
                layers: &nan_w,
                ..spec
            },
            &meta,
            &mut buf
        ),
        Err(ModelError::InvalidSpec)
    );
    // Limits.
    let square = [0.0f32; 4];
    let mid = FloatLayer {
        in_dim: 2,
        out_dim: 2,
        weights: &square,
        layout: WeightLayout::OutIn,
        bias: &[0.0, 0.0],
        activation: Activation::Identity,
    };
    let deep: Vec<FloatLayer> = std::iter::repeat_n(mid, 8).chain([l[1]]).collect();
    assert_eq!(
        encode_f32(
            &FloatModelSpec {
                layers: &deep,
                ..spec
            },
            &meta,
            &mut buf
        ),
        Err(ModelError::LimitsExceeded)
    );
    let wide_w = vec![0.0f32; 2 * 65];
    let wide_b = vec![0.0f32; 65];
    let wide = [FloatLayer {
        in_dim: 2,
        out_dim: 65,
        weights: &wide_w,
        layout: WeightLayout::OutIn,
        bias: &wide_b,
        activation: Activation::Identity,
    }];
    assert_eq!(
        encode_f32(
            &FloatModelSpec {
                layers: &wide,
                ..spec
            },
            &meta,
            &mut buf
        ),
        Err(ModelError::LimitsExceeded)
    );
    let long_env = "e".repeat(65);
    assert_eq!(
        encode_f32(&spec, &Metadata::new(&long_env, &[], 0), &mut buf),
        Err(ModelError::LimitsExceeded)
    );
    assert_eq!(
        encode_f32(&spec, &Metadata::new("e", &["x"], 0), &mut buf),
        Err(ModelError::InvalidSpec)
    );
    assert_eq!(
        encode_f32(
            &spec,
            &Metadata {
                float_iou: 1.5,
                ..meta
            },
            &mut buf
        ),
        Err(ModelError::InvalidSpec)
    );
    // Invalid verdict records (format v4), for both encoders.
    let v = |members: u16, calibration: f32, held_out_feasible: f32, spread: f32| VerdictInfo {
        members,
        calibration,
        held_out_feasible,
        spread,
    };
    for verdict in [
        v(1025, 0.95, 0.96, 0.03),
        v(u16::MAX, f32::NAN, f32::NAN, f32::NAN),
        v(0, 0.95, f32::NAN, f32::NAN),
        v(0, f32::NAN, 0.5, f32::NAN),
        v(0, f32::NAN, f32::NAN, 0.5),
        v(5, 0.0, 0.5, 0.5),
        v(5, 1.01, 0.5, 0.5),
        v(5, f32::INFINITY, 0.5, 0.5),
        v(5, 0.9, -0.1, 0.5),
        v(5, 0.9, f32::INFINITY, 0.5),
        v(5, 0.9, 0.5, 1.5),
        v(5, 0.9, 0.5, f32::NEG_INFINITY),
    ] {
        assert!(!verdict.is_valid(), "{verdict:?}");
        let meta = Metadata { verdict, ..meta };
        assert_eq!(
            encode_f32(&spec, &meta, &mut buf),
            Err(ModelError::InvalidSpec),
            "{verdict:?}"
        );
        assert_eq!(
            encode_int8(&spec, circle::calibration(), &meta, &mut buf),
            Err(ModelError::InvalidSpec),
            "{verdict:?}"
        );
    }
    // Widest and deepest permitted models encode and load.
    let w64 = vec![0.01f32; 64 * 64];
    let b64 = vec![0.1f32; 64];
    let w_in = vec![0.5f32; 2 * 64];
    let w_out = vec![-0.2f32; 64];
    let mut layers = vec![FloatLayer {
        in_dim: 2,
        out_dim: 64,
        weights: &w_in,
        layout: WeightLayout::OutIn,
        bias: &b64,
        activation: Activation::LeakyRelu { slope: 0.01 },
    }];
    layers.extend(std::iter::repeat_n(
        FloatLayer {
            in_dim: 64,
            out_dim: 64,
            weights: &w64,
            layout: WeightLayout::InOut,
            bias: &b64,
            activation: Activation::LeakyRelu { slope: 0.2 },
        },
        6,
    ));
    layers.push(FloatLayer {
        in_dim: 64,
        out_dim: 1,
        weights: &w_out,
        layout: WeightLayout::OutIn,
        bias: &[0.3],
        activation: Activation::Identity,
    });
    let big = FloatModelSpec {
        layers: &layers,
        ..spec
    };
    let mut buf = vec![0u8; encoded_len_bound(&big, &meta)];
    let n = encode_f32(&big, &meta, &mut buf).unwrap();
    let m = ConstraintModel::from_bytes(&buf[..n]).unwrap();
    assert_eq!(m.layer_count(), 8);
    exercise(&m);
    // int8: two adjacent 64-wide hidden layers need 128 scratch slots > MAX_SCRATCH = 64.
    assert_eq!(
        encode_int8(&big, circle::calibration(), &meta, &mut buf),
        Err(ModelError::LimitsExceeded)
    );
    // The widest and deepest int8 model that fits: 2 → 32 → 32 ×6 → 1 (32 + 32 = 64 slots).
    let w32 = vec![0.02f32; 2 * 32];
    let w3232 = vec![-0.03f32; 32 * 32];
    let w_out32 = vec![0.2f32; 32];
    let mut layers = vec![FloatLayer {
        in_dim: 2,
        out_dim: 32,
        weights: &w32,
        layout: WeightLayout::OutIn,
        bias: &b64[..32],
        activation: Activation::LeakyRelu { slope: 0.2 },
    }];
    layers.extend(std::iter::repeat_n(
        FloatLayer {
            in_dim: 32,
            out_dim: 32,
            weights: &w3232,
            layout: WeightLayout::InOut,
            bias: &b64[..32],
            activation: Activation::LeakyRelu { slope: 0.0 },
        },
        6,
    ));
    layers.push(FloatLayer {
        in_dim: 32,
        out_dim: 1,
        weights: &w_out32,
        layout: WeightLayout::OutIn,
        bias: &[0.3],
        activation: Activation::Identity,
    });
    let deep = FloatModelSpec {
        layers: &layers,
        ..spec
    };
    let n = encode_int8(&deep, circle::calibration(), &meta, &mut buf).unwrap();
    let m = ConstraintModel::from_bytes(&buf[..n]).unwrap();
    assert_eq!(m.layer_count(), 8);
    exercise(&m);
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
