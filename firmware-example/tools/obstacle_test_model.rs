//! The project's Point-Obstacle test model: a hand-constructed 2→16→16→1 ReLU MLP that approximates the
//! true obstacle (rectangle ∪ disc) conservatively, quantised with `pucl-core`'s int8 encoder into
//! `models/test/point-obstacle-test.pucl`. It stands in for the trained `models/point-obstacle.pucl` until
//! that exists: same shape as the paper's Point-Obstacle constraint net, so the firmware's measurements
//! are representative.
//!
//! Deterministic (no training, no randomness). `tests/tests/firmware.rs` includes this file and checks
//! that the committed file equals a fresh encoding; regenerate with
//! `PUCL_REGENERATE_TEST_MODELS=1 cargo test -p pucl-tests --test firmware obstacle_test_model`.
//!
//! # Construction (in state units; the network input is normalised, the first layer absorbs that)
//! - Layer 1 (16 ReLU units): the 4 outward half-plane distances of the rectangle
//!   `x − 2.9, −2 − x, y − 2, −1.9 − y`, and the 12 outward half-plane distances
//!   `n_k·(p − c) − 2` of the regular 12-gon with inradius 2 around the disc centre `c = (3, 2)`
//!   (`n_k` at angles `k·30°`), which contains the disc.
//!   `A = Σ rect units` and `B = Σ 12-gon units` are 0 inside the rectangle / 12-gon and grow with the
//!   distance outside it.
//! - Layer 2 (16 ReLU units): `relu(δ_k − A)` and `relu(δ_k − B)` for `δ_k = 0.5 + k/8`, k = 0..7;
//!   `φ(v) = Σ_k relu(δ_k − v)` is 0 far away and rises towards the obstacle.
//! - Output: `logit = logit(d) + K · (φ(ε) − φ(A) − φ(B))`, so a state is feasible iff
//!   `φ(A) + φ(B) < φ(ε)`: at least a margin `ε` outside the 12-gon ⊇ disc and the rectangle (more near
//!   the concave corners where both are close).

use pucl_core::robot::obstacle;
use pucl_core::{
    encode_f32, encode_int8, encoded_len_bound, Activation, ConstraintModel, FloatLayer,
    FloatModelSpec, Metadata, WeightLayout,
};

/// The threshold d (the paper's Point-Obstacle value).
pub const D: f32 = 0.2;
/// Margin outside the obstacle polygon at which the model's boundary lies (state units).
pub const MARGIN: f32 = 0.2;
/// Output gain K.
pub const GAIN: f32 = 0.5;
/// Environment name recorded in the file.
pub const ENV: &str = "point-obstacle";
/// State names recorded in the file.
pub const STATE_NAMES: [&str; 3] = ["x", "y", "psi"];
/// Seed recorded in the file (hand-made model: 0).
pub const SEED: u64 = 0;
/// Network inputs: x and y of [x, y, ψ].
pub const INPUTS: [usize; 2] = [0, 1];
/// Normalisation: the network sees `(s − MEAN) · SCALE`.
pub const MEAN: [f32; 2] = [2.5, 2.0];
/// Normalisation scale.
pub const SCALE: [f32; 2] = [0.2, 0.1];
/// Path of the committed file, relative to the repository root.
pub const PATH: &str = "models/test/point-obstacle-test.pucl";

const HIDDEN: usize = 16;
const SIDES: usize = 12;

fn deltas() -> [f32; 8] {
    core::array::from_fn(|k| 0.5 + k as f32 / 8.0)
}

/// The float network's weights (row-major `[out][in]`).
pub struct Net {
    w1: [f32; HIDDEN * 2],
    b1: [f32; HIDDEN],
    w2: [f32; HIDDEN * HIDDEN],
    b2: [f32; HIDDEN],
    w3: [f32; HIDDEN],
    b3: [f32; 1],
}

impl Net {
    /// Builds the network described in the module docs.
    pub fn new() -> Net {
        // Half-planes a·p + c (p in state units), then expressed in the normalised input u:
        // p_j = MEAN_j + u_j / SCALE_j.
        let mut planes = [(0.0f32, 0.0f32, 0.0f32); HIDDEN];
        let [x0, x1, y0, y1] = obstacle::RECT;
        planes[0] = (1.0, 0.0, -x1);
        planes[1] = (-1.0, 0.0, x0);
        planes[2] = (0.0, 1.0, -y1);
        planes[3] = (0.0, -1.0, y0);
        let [cx, cy] = obstacle::DISC_CENTRE;
        for k in 0..SIDES {
            let t = k as f64 * core::f64::consts::PI / 6.0;
            let (nx, ny) = (t.cos() as f32, t.sin() as f32);
            planes[4 + k] = (nx, ny, -(nx * cx + ny * cy) - obstacle::DISC_RADIUS);
        }
        let mut w1 = [0.0; HIDDEN * 2];
        let mut b1 = [0.0; HIDDEN];
        for (o, &(ax, ay, c)) in planes.iter().enumerate() {
            w1[2 * o] = ax / SCALE[0];
            w1[2 * o + 1] = ay / SCALE[1];
            b1[o] = ax * MEAN[0] + ay * MEAN[1] + c;
        }
        let mut w2 = [0.0; HIDDEN * HIDDEN];
        let mut b2 = [0.0; HIDDEN];
        for (k, delta) in deltas().into_iter().enumerate() {
            // Unit 2k: δ_k − A (A = rectangle units 0..4); unit 2k+1: δ_k − B (B = 12-gon units 4..16).
            for i in 0..HIDDEN {
                let rect = i < 4;
                w2[(2 * k) * HIDDEN + i] = if rect { -1.0 } else { 0.0 };
                w2[(2 * k + 1) * HIDDEN + i] = if rect { 0.0 } else { -1.0 };
            }
            b2[2 * k] = delta;
            b2[2 * k + 1] = delta;
        }
        let phi_margin: f32 = deltas().iter().map(|d| (d - MARGIN).max(0.0)).sum();
        let logit_d = (D / (1.0 - D)).ln();
        Net {
            w1,
            b1,
            w2,
            b2,
            w3: [-GAIN; HIDDEN],
            b3: [logit_d + GAIN * phi_margin],
        }
    }

    fn layers(&self) -> [FloatLayer<'_>; 3] {
        let relu = Activation::LeakyRelu { slope: 0.0 };
        [
            FloatLayer {
                in_dim: 2,
                out_dim: HIDDEN,
                weights: &self.w1,
                layout: WeightLayout::OutIn,
                bias: &self.b1,
                activation: relu,
            },
            FloatLayer {
                in_dim: HIDDEN,
                out_dim: HIDDEN,
                weights: &self.w2,
                layout: WeightLayout::OutIn,
                bias: &self.b2,
                activation: relu,
            },
            FloatLayer {
                in_dim: HIDDEN,
                out_dim: 1,
                weights: &self.w3,
                layout: WeightLayout::OutIn,
                bias: &self.b3,
                activation: Activation::Identity,
            },
        ]
    }
}

impl Default for Net {
    fn default() -> Self {
        Net::new()
    }
}

/// Calibration states: where the firmware's Point-Obstacle loop queries the model (x ∈ [−2, 7],
/// y ∈ [−7, 11], ψ = 0), a superset of the IoU grid.
pub fn calibration() -> impl Iterator<Item = [f32; 3]> {
    (0..=180)
        .flat_map(|i| (0..=180).map(move |j| [-2.0 + 0.05 * i as f32, -7.0 + 0.1 * j as f32, 0.0]))
}

/// The Point-Obstacle IoU grid: x ∈ [−1, 6) step 0.05, y ∈ [−7, 5) step 0.1 (140 × 120), ψ = 0.
pub fn iou_grid() -> impl Iterator<Item = [f32; 3]> {
    (0..140)
        .flat_map(|i| (0..120).map(move |j| [-1.0 + 0.05 * i as f32, -7.0 + 0.1 * j as f32, 0.0]))
}

/// IoU of the infeasible sets of `model` and the true constraint on the IoU grid.
pub fn iou(model: &ConstraintModel<'_>) -> f32 {
    let (mut both, mut either) = (0u32, 0u32);
    for s in iou_grid() {
        let truth = obstacle::infeasible(s[0], s[1]);
        let pred = !model.is_feasible(&s);
        both += u32::from(truth && pred);
        either += u32::from(truth || pred);
    }
    both as f32 / either as f32
}

fn encode_with(meta: &Metadata<'_>, int8: bool) -> Vec<u8> {
    let net = Net::new();
    let layers = net.layers();
    let spec = FloatModelSpec {
        state_dim: 3,
        inputs: &INPUTS,
        mean: &MEAN,
        scale: &SCALE,
        layers: &layers,
        threshold: D,
    };
    let mut buf = vec![0u8; encoded_len_bound(&spec, meta)];
    let n = if int8 {
        encode_int8(&spec, calibration(), meta, &mut buf)
    } else {
        encode_f32(&spec, meta, &mut buf)
    }
    .expect("the obstacle test model encodes");
    buf.truncate(n);
    buf
}

/// The int8 `.pucl` file, with the float IoU, quantised IoU and float/int8 agreement (on the IoU grid)
/// recorded in its metadata.
pub fn encode() -> Vec<u8> {
    let plain = Metadata::new(ENV, &STATE_NAMES, SEED);
    let f32_bytes = encode_with(&plain, false);
    let int8_bytes = encode_with(&plain, true);
    let float = ConstraintModel::from_bytes(&f32_bytes).expect("f32 model loads");
    let quant = ConstraintModel::from_bytes(&int8_bytes).expect("int8 model loads");
    let (mut agree, mut total) = (0u32, 0u32);
    for s in iou_grid() {
        agree += u32::from(float.is_feasible(&s) == quant.is_feasible(&s));
        total += 1;
    }
    let meta = Metadata {
        float_iou: iou(&float),
        quant_iou: iou(&quant),
        agreement: agree as f32 / total as f32,
        ..plain
    };
    encode_with(&meta, true)
}
