//! The encoders refuse what the format cannot hold (bad specs, calibration, metadata, limits) with the
//! documented error, and accept what it can.

mod common;

use common::circle;
use common::files::exercise;
use pucl_core::{
    encode_f32, encode_int8, encoded_len_bound, Activation, ConstraintModel, FloatLayer,
    FloatModelSpec, Metadata, ModelError, VerdictInfo, WeightLayout,
};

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
