//! Format stability: golden bytes, every field read back as written, header version and magic.

mod common;

use common::circle;
use common::files::{body, format_4_of, frame, sample_files};
use common::reference::Verdict;
use pucl_core::format::crc32;
use pucl_core::{
    encode_f32, encode_int8, encoded_len_bound, Activation, ConstraintModel, Metadata, ModelError,
    ModelKind, VerdictInfo,
};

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
    assert_eq!(&g[..6], b"PUCL\x05\x00");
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
        // An int8 file stores the slope rounded down to a short fixed-point slope (204·2^-11).
        let slope = if kind == ModelKind::Int8 {
            0.099609375
        } else {
            0.1
        };
        assert_eq!(
            m.layer_shape(0),
            Some((2, 2, Activation::LeakyRelu { slope }))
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
fn wrong_version_and_magic() {
    let mut f = circle::encode_int8();
    for version in [1, 2, 3, 4] {
        // Format versions 1 to 4 are not read any more.
        f[4] = version;
        assert_eq!(
            ConstraintModel::from_bytes(&f).err(),
            Some(ModelError::UnsupportedVersion)
        );
    }
    f[4] = 6;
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
/// correctly framed and checksummed as version 3; behind the current header its body is `Malformed`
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
    // The shipped v3 golden file's successors: version 4 was 13 bytes longer than v3; version 5
    // adds the six pads of its three layers (a length byte and 0–3 zeros each), 10 bytes here.
    let g = std::fs::read(circle::INT8_PATH).unwrap();
    assert_eq!(g.len(), 188 + 13 + 10);
    assert_eq!(format_4_of(&g).len(), 188 + 13);
}

/// A version-4 file (no pads before the layers' sections) is refused with `UnsupportedVersion`; its
/// body behind a version-5 header is `Malformed` (a section's length is read as a pad length, or a
/// section is not 4-aligned).
#[test]
fn version_4_files_are_refused() {
    for file in sample_files() {
        let v4 = format_4_of(&file);
        assert_eq!(
            ConstraintModel::from_bytes(&v4).err(),
            Some(ModelError::UnsupportedVersion)
        );
        assert_eq!(
            ConstraintModel::from_bytes(&frame(body(&v4))).err(),
            Some(ModelError::Malformed)
        );
    }
}

/// The pads of format 5: a non-zero pad byte, or a pad one byte longer or shorter (the section
/// then starts off a multiple of 4), is `Malformed`; every section of a valid file starts at a file
/// offset that is a multiple of 4 (checked by `format_4_of`).
#[test]
fn pads_are_zero_and_align_each_section() {
    for file in sample_files() {
        let v4_body = body(&format_4_of(&file)).to_vec();
        let b = body(&file).to_vec();
        // The first byte where the two bodies differ is the first layer's first pad length.
        let at = b.iter().zip(&v4_body).position(|(x, y)| x != y).unwrap();
        let pad = usize::from(b[at]);
        assert!(pad < 4, "pad length {pad}");
        if pad > 0 {
            let mut nonzero = b.clone();
            nonzero[at + 1] = 1;
            assert_eq!(
                ConstraintModel::from_bytes(&frame(&nonzero)).err(),
                Some(ModelError::Malformed)
            );
            let mut shorter = b.clone();
            shorter.remove(at + 1);
            shorter[at] -= 1;
            assert_eq!(
                ConstraintModel::from_bytes(&frame(&shorter)).err(),
                Some(ModelError::Malformed)
            );
        }
        let mut longer = b.clone();
        longer.insert(at + 1, 0);
        longer[at] += 1;
        assert_eq!(
            ConstraintModel::from_bytes(&frame(&longer)).err(),
            Some(ModelError::Malformed)
        );
    }
}
