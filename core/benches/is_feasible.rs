//! `is_feasible` of a random 3→16→16→1 LeakyReLU model (int8 and f32) and of the shipped 2→16→16→1
//! models (`models/point-obstacle.pucl`, `models/point-circle.pucl`, int8 and f32), one state per call;
//! `is_feasible_batch` over a 64 × 64 grid of states (4,096 per call: the per-state time is the call's
//! time / 4,096, criterion's `thrpt` line gives states per second); `from_bytes`.
//!
//! `cargo bench -p pucl-core --bench is_feasible`

#[path = "../tests/common/random_mlp.rs"]
mod random_mlp;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use pucl_core::ConstraintModel;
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

fn single(c: &mut Criterion, name: &str, bytes: &[u8], states: &[[f32; 3]]) {
    let model = ConstraintModel::from_bytes(bytes).expect("loads");
    let mut k = 0usize;
    c.bench_function(&format!("is_feasible {name}"), |b| {
        b.iter(|| {
            k = (k + 1) & 1023;
            black_box(model.is_feasible(black_box(&states[k])))
        })
    });
}

fn batch(c: &mut Criterion, name: &str, bytes: &[u8], grid: &[f32]) {
    let model = ConstraintModel::from_bytes(bytes).expect("loads");
    let mut out = vec![false; GRID * GRID];
    let mut g = c.benchmark_group("is_feasible_batch");
    g.throughput(Throughput::Elements((GRID * GRID) as u64));
    g.bench_function(format!("{name} grid {}", GRID * GRID), |b| {
        b.iter(|| {
            model
                .is_feasible_batch(black_box(grid), black_box(&mut out))
                .expect("lengths match");
            black_box(&out);
        })
    });
    g.finish();
}

fn bench(c: &mut Criterion) {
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
    c.bench_function("from_bytes int8 3-16-16-1", |b| {
        b.iter(|| black_box(ConstraintModel::from_bytes(black_box(&int8)).is_ok()))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
