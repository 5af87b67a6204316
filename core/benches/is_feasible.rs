//! `is_feasible` of a random 3→16→16→1 LeakyReLU model (int8 and f32) and of the shipped 2→16→16→1
//! models (`models/point-obstacle.pucl`, `models/point-circle.pucl`, int8 and f32), one state per call;
//! `is_feasible_batch` over a 64 × 64 grid of states (4,096 per call: the per-state time is the call's
//! time / 4,096, criterion's `thrpt` line gives states per second); `from_bytes`; and, as the peer in the
//! same run, a burn 0.22 (flex backend) forward pass of the same f32 Point-Obstacle network (its weights
//! read from `models/point-obstacle-f32.pucl`), one state and a batch of the 4,096 grid states, each
//! ending in the verdict `logit > logit(d)`.
//!
//! The same through a `HostModel` (one state, the grid, and its construction), with the widest lanes
//! the processor has and, for the ratio, the narrower ones (`HostModel::with_host_lanes`).
//!
//! `cargo bench -p pucl-core --bench is_feasible`

#[path = "../tests/common/random_mlp.rs"]
mod random_mlp;

use burn::module::Param;
use burn::nn::Linear;
use burn::tensor::{activation, Device, Tensor, TensorData};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use pucl_core::{Channel, ConstraintModel, HostLanes, HostModel, StateError};
use random_mlp::{RandomMlp, Rng};
use std::hint::black_box;

static OBSTACLE: &[u8] = include_bytes!("../../models/point-obstacle.pucl");
static OBSTACLE_F32: &[u8] = include_bytes!("../../models/point-obstacle-f32.pucl");
static CIRCLE: &[u8] = include_bytes!("../../models/point-circle.pucl");
static CIRCLE_F32: &[u8] = include_bytes!("../../models/point-circle-f32.pucl");

/// Number of states per `is_feasible_batch` call: a 64 × 64 grid.
const GRID: usize = 64;

/// 1,024 random states `[x, y, ψ]` in `[-10, 10]³`.
fn random_states() -> Vec<[f32; 3]> {
    let mut rng = Rng(3);
    (0..1024)
        .map(|_| {
            [
                rng.uniform(-10.0, 10.0),
                rng.uniform(-10.0, 10.0),
                rng.uniform(-10.0, 10.0),
            ]
        })
        .collect()
}

/// A 64 × 64 grid over `(x, y) ∈ [-12, 12]²` (ψ = 0.3), row-major, 3 entries per state.
fn grid_states() -> Vec<f32> {
    let at = |k: usize| -12.0 + 24.0 * k as f32 / (GRID - 1) as f32;
    (0..GRID * GRID)
        .flat_map(|k| [at(k % GRID), at(k / GRID), 0.3])
        .collect()
}

/// One verdict per iteration, cycling through `states`, under the benchmark id `id`.
fn one_state(c: &mut Criterion, id: &str, states: &[[f32; 3]], verdict: impl Fn(&[f32]) -> bool) {
    let mut k = 0usize;
    c.bench_function(id, |b| {
        b.iter(|| {
            k = (k + 1) & 1023;
            black_box(verdict(black_box(&states[k])))
        })
    });
}

/// The verdicts of the whole grid per iteration, in benchmark group `group` (throughput: states).
fn grid_batch(
    c: &mut Criterion,
    group: &str,
    name: &str,
    grid: &[f32],
    verdicts: impl Fn(&[f32], &mut [bool]) -> Result<(), StateError>,
) {
    let mut out = vec![false; GRID * GRID];
    let mut g = c.benchmark_group(group);
    g.throughput(Throughput::Elements((GRID * GRID) as u64));
    g.bench_function(format!("{name} grid {}", GRID * GRID), |b| {
        b.iter(|| {
            verdicts(black_box(grid), black_box(&mut out)).expect("lengths match");
            black_box(&out);
        })
    });
    g.finish();
}

fn single(c: &mut Criterion, name: &str, bytes: &[u8], states: &[[f32; 3]]) {
    let model = ConstraintModel::from_bytes(bytes).expect("loads");
    one_state(c, &format!("is_feasible {name}"), states, |s| {
        model.is_feasible(s)
    });
}

/// The same through a [`HostModel`] (the network decoded once for the host's vector lanes).
fn host_single(c: &mut Criterion, name: &str, bytes: &[u8], states: &[[f32; 3]]) {
    let model = ConstraintModel::from_bytes(bytes).expect("loads");
    let host = HostModel::new(&model);
    one_state(c, &format!("HostModel::is_feasible {name}"), states, |s| {
        host.is_feasible(s)
    });
}

/// [`host_single`] with the lanes `kind` (the narrower ones on the same processor, for the ratio),
/// if this processor has them.
fn lanes_single(c: &mut Criterion, kind: HostLanes, name: &str, bytes: &[u8], states: &[[f32; 3]]) {
    let model = ConstraintModel::from_bytes(bytes).expect("loads");
    let Some(host) = HostModel::with_host_lanes(&model, kind) else {
        return;
    };
    one_state(
        c,
        &format!("HostModel {kind:?} is_feasible {name}"),
        states,
        |s| host.is_feasible(s),
    );
}

/// [`host_batch`] with the lanes `kind` (the narrower ones on the same processor, for the ratio),
/// if this processor has them.
fn lanes_batch(c: &mut Criterion, kind: HostLanes, name: &str, bytes: &[u8], grid: &[f32]) {
    let model = ConstraintModel::from_bytes(bytes).expect("loads");
    let Some(host) = HostModel::with_host_lanes(&model, kind) else {
        return;
    };
    grid_batch(
        c,
        &format!("HostModel {kind:?} is_feasible_batch"),
        name,
        grid,
        |s, o| host.is_feasible_batch(s, o),
    );
}

fn batch(c: &mut Criterion, name: &str, bytes: &[u8], grid: &[f32]) {
    let model = ConstraintModel::from_bytes(bytes).expect("loads");
    grid_batch(c, "is_feasible_batch", name, grid, |s, o| {
        model.is_feasible_batch(s, o)
    });
}

fn host_batch(c: &mut Criterion, name: &str, bytes: &[u8], grid: &[f32]) {
    let model = ConstraintModel::from_bytes(bytes).expect("loads");
    let host = HostModel::new(&model);
    grid_batch(c, "HostModel::is_feasible_batch", name, grid, |s, o| {
        host.is_feasible_batch(s, o)
    });
}

/// The f32 model as a burn network: normalisation, then `Linear` layers with the stored weights and
/// biases, LeakyReLU between them.
struct BurnMlp {
    inputs: Vec<usize>,
    norm: Vec<(f32, f32)>,
    layers: Vec<(Linear, f32)>,
    threshold: f32,
    device: Device,
}

impl BurnMlp {
    fn new(model: &ConstraintModel<'_>) -> Self {
        let device = Device::flex();
        let layers = (0..model.layer_count())
            .map(|l| {
                let layer = model.layer(l).expect("layer");
                let (n, m) = (layer.in_dim(), layer.out_dim());
                // burn stores the weight as [d_input, d_output].
                let mut w = vec![0.0f32; n * m];
                for i in 0..n {
                    for o in 0..m {
                        w[i * m + o] = layer.stored_weight(o, i).expect("weight");
                    }
                }
                let b: Vec<f32> = (0..m)
                    .map(|o| match layer.channel(o) {
                        Some(Channel::F32 { bias }) => bias,
                        _ => panic!("an f32 model"),
                    })
                    .collect();
                let linear = Linear {
                    weight: Param::from_data(TensorData::new(w, [n, m]), &device),
                    bias: Some(Param::from_data(TensorData::new(b, [m]), &device)),
                };
                (linear, layer.activation().negative_slope())
            })
            .collect();
        BurnMlp {
            inputs: model.inputs().iter().map(|&i| i as usize).collect(),
            norm: (0..model.inputs().len())
                .map(|j| model.normalisation(j).expect("normalisation"))
                .collect(),
            layers,
            threshold: model.logit_threshold(),
            device,
        }
    }

    /// The verdicts of `states` (row-major, `dim` entries each) from one batched forward pass.
    fn verdicts(&self, states: &[f32], dim: usize) -> Vec<bool> {
        let n = states.len() / dim;
        let mut x = Vec::with_capacity(n * self.inputs.len());
        for s in states.chunks_exact(dim) {
            for (&i, &(mean, scale)) in self.inputs.iter().zip(&self.norm) {
                x.push((s[i] - mean) * scale);
            }
        }
        let mut h =
            Tensor::<2>::from_data(TensorData::new(x, [n, self.inputs.len()]), &self.device);
        let last = self.layers.len() - 1;
        for (k, (layer, slope)) in self.layers.iter().enumerate() {
            h = layer.forward(h);
            if k < last {
                h = activation::leaky_relu(h, f64::from(*slope));
            }
        }
        let logits = h.into_data().try_into_vec::<f32>().expect("f32");
        logits.iter().map(|&l| l > self.threshold).collect()
    }
}

fn burn_forward(c: &mut Criterion, states: &[[f32; 3]], grid: &[f32]) {
    let model = ConstraintModel::from_bytes(OBSTACLE_F32).expect("loads");
    let mlp = BurnMlp::new(&model);
    // The burn network gives the pucl f32 verdicts (up to f32 summation order near the threshold).
    let flat: Vec<f32> = states.iter().flatten().copied().collect();
    let agree = mlp
        .verdicts(&flat, 3)
        .iter()
        .zip(states)
        .filter(|(v, s)| **v == model.is_feasible(&s[..]))
        .count();
    assert!(
        agree + 2 >= states.len(),
        "burn and pucl disagree on {} states",
        states.len() - agree
    );
    let mut k = 0usize;
    c.bench_function("burn flex forward f32 point-obstacle one state", |b| {
        b.iter(|| {
            k = (k + 1) & 1023;
            black_box(mlp.verdicts(black_box(&states[k][..]), 3))
        })
    });
    let mut g = c.benchmark_group("burn flex forward batch");
    g.throughput(Throughput::Elements((GRID * GRID) as u64));
    g.bench_function(format!("f32 point-obstacle grid {}", GRID * GRID), |b| {
        b.iter(|| black_box(mlp.verdicts(black_box(grid), 3)))
    });
    g.finish();
}

fn bench(c: &mut Criterion) {
    let probe = ConstraintModel::from_bytes(CIRCLE).expect("loads");
    eprintln!(
        "HostModel lanes on this processor: {:?}",
        HostModel::new(&probe).lanes()
    );
    let mlp = RandomMlp::new(42, 3, &[16, 16], 0.01, 0.3);
    let (int8, f32_bytes) = mlp.encode(&mlp.calibration(7, 2000));
    let states = random_states();
    let grid = grid_states();
    single(c, "int8 3-16-16-1", &int8, &states);
    single(c, "f32 3-16-16-1", &f32_bytes, &states);
    single(c, "int8 point-obstacle", OBSTACLE, &states);
    single(c, "int8 point-circle", CIRCLE, &states);
    single(c, "f32 point-obstacle", OBSTACLE_F32, &states);
    single(c, "f32 point-circle", CIRCLE_F32, &states);
    batch(c, "int8 point-obstacle", OBSTACLE, &grid);
    batch(c, "int8 point-circle", CIRCLE, &grid);
    batch(c, "int8 3-16-16-1", &int8, &grid);
    batch(c, "f32 point-obstacle", OBSTACLE_F32, &grid);
    host_single(c, "int8 point-obstacle", OBSTACLE, &states);
    host_single(c, "int8 point-circle", CIRCLE, &states);
    host_single(c, "f32 point-obstacle", OBSTACLE_F32, &states);
    host_single(c, "f32 point-circle", CIRCLE_F32, &states);
    host_batch(c, "int8 point-obstacle", OBSTACLE, &grid);
    host_batch(c, "int8 point-circle", CIRCLE, &grid);
    // The narrower lanes (portable: SSE2 / NEON; AVX2) on the same processor, for the ratio.
    lanes_single(c, HostLanes::Portable, "int8 point-circle", CIRCLE, &states);
    lanes_single(
        c,
        HostLanes::Portable,
        "f32 point-circle",
        CIRCLE_F32,
        &states,
    );
    lanes_single(c, HostLanes::Avx2, "int8 point-circle", CIRCLE, &states);
    lanes_batch(c, HostLanes::Portable, "int8 point-circle", CIRCLE, &grid);
    lanes_batch(c, HostLanes::Avx2, "int8 point-circle", CIRCLE, &grid);
    c.bench_function("HostModel::new int8 point-obstacle", |b| {
        let model = ConstraintModel::from_bytes(OBSTACLE).expect("loads");
        b.iter(|| black_box(HostModel::new(black_box(&model))))
    });
    burn_forward(c, &states, &grid);
    c.bench_function("from_bytes int8 3-16-16-1", |b| {
        b.iter(|| black_box(ConstraintModel::from_bytes(black_box(&int8)).is_ok()))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
