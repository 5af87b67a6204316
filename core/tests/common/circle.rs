//! The hand-made Point-Circle constraint model: a 2→2→1 LeakyReLU MLP whose float logit crosses
//! `logit(d)` exactly at x = ±5.95 (feasible iff |x| < 5.95, y is ignored): a margin of 0.05 inside the
//! true constraint |x| < 6, larger than the int8 model's error (bound / 2.25 ≈ 0.03 in x), as a safety
//! filter's model needs (with no margin a filter that rides the boundary crosses it by the error).
//!
//! Shared by `examples/make_test_models.rs` (which writes `tests/data/circle-handmade*.pucl`) and the
//! golden-bytes test (which re-encodes it and compares byte for byte).
//!
//! Network input u = (x / 13, y / 13). Hidden: h1 = lrelu(13·u_x − 4) = lrelu(x − 4),
//! h2 = lrelu(−x − 4), slope 0.1. Output: logit = logit(d) + 2.3875 − 2.5·(h1 + h2). For |x| ≤ 4 the
//! logit is logit(d) + 4.3875; at |x| = 5.95 it is exactly logit(d); beyond 4 it falls by 2.25 per unit
//! of x.
#![allow(dead_code)]

use pucl_core::{Activation, FloatLayer, FloatModelSpec, Metadata, WeightLayout};

/// The threshold d (= 0.5·f with label frequency f = 0.5).
pub const D: f32 = 0.25;
/// Seed recorded in the file (the model is hand-made, not trained).
pub const SEED: u64 = 0;
/// Environment name recorded in the file.
pub const ENV: &str = "point-circle";
/// State names recorded in the file.
pub const STATE_NAMES: [&str; 3] = ["x", "y", "psi"];

pub const INPUTS: [usize; 2] = [0, 1];
pub const MEAN: [f32; 2] = [0.0, 0.0];
pub const SCALE: [f32; 2] = [1.0 / 13.0, 1.0 / 13.0];
pub const W1: [f32; 4] = [13.0, 0.0, -13.0, 0.0];
pub const B1: [f32; 2] = [-4.0, -4.0];
pub const W2: [f32; 2] = [-2.5, -2.5];
/// logit(0.25) + 2.3875 = ln(1/3) + 2.3875.
pub const B2: [f32; 1] = [1.288_887_7];
/// Where the float model's boundary lies: feasible iff |x| < BOUNDARY.
pub const BOUNDARY: f32 = 5.95;

pub const LAYERS: [FloatLayer<'static>; 2] = [
    FloatLayer {
        in_dim: 2,
        out_dim: 2,
        weights: &W1,
        layout: WeightLayout::OutIn,
        bias: &B1,
        activation: Activation::LeakyRelu { slope: 0.1 },
    },
    FloatLayer {
        in_dim: 2,
        out_dim: 1,
        weights: &W2,
        layout: WeightLayout::OutIn,
        bias: &B2,
        activation: Activation::Identity,
    },
];

/// The float model.
pub fn spec() -> FloatModelSpec<'static> {
    FloatModelSpec {
        state_dim: 3,
        inputs: &INPUTS,
        mean: &MEAN,
        scale: &SCALE,
        layers: &LAYERS,
        threshold: D,
    }
}

/// Metadata of the file (IoUs and agreement are unknown for a hand-made model).
pub fn meta() -> Metadata<'static> {
    Metadata::new(ENV, &STATE_NAMES, SEED)
}

/// Calibration states: the Point-Circle IoU grid, x, y in [−13, 13] step 0.1 (ψ = 0).
pub fn calibration() -> impl Iterator<Item = [f32; 3]> {
    (0..=260)
        .flat_map(|i| (0..=260).map(move |j| [-13.0 + 0.1 * i as f32, -13.0 + 0.1 * j as f32, 0.0]))
}

/// The committed int8 file.
pub const INT8_PATH: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/data/circle-handmade.pucl"
);
/// The committed f32 file.
pub const F32_PATH: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/data/circle-handmade-f32.pucl"
);

/// Encodes the int8 model.
pub fn encode_int8() -> Vec<u8> {
    let mut buf = vec![0u8; pucl_core::encoded_len_bound(&spec(), &meta())];
    let n = pucl_core::encode_int8(&spec(), calibration(), &meta(), &mut buf)
        .expect("circle model encodes");
    buf.truncate(n);
    buf
}

/// Encodes the f32 model.
pub fn encode_f32() -> Vec<u8> {
    let mut buf = vec![0u8; pucl_core::encoded_len_bound(&spec(), &meta())];
    let n = pucl_core::encode_f32(&spec(), &meta(), &mut buf).expect("circle model encodes");
    buf.truncate(n);
    buf
}
