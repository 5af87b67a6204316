//! `is_feasible` of a random 3→16→16→1 LeakyReLU model (int8 and f32) and of the shipped 2→16→16→1
//! models (`models/point-obstacle.pucl`, `models/point-circle.pucl`, int8 and f32), one state per call;
//! `is_feasible_batch` over a 64 × 64 grid of states (4,096 per call: the per-state time is the call's
//! time / 4,096, criterion's `thrpt` line gives states per second); `from_bytes`; and, as the peer in the
//! same run, a burn 0.22 (flex backend) forward pass of the same f32 Point-Obstacle network (its weights
//! read from `models/point-obstacle-f32.pucl`), one state and a batch of the 4,096 grid states, each
//! ending in the verdict `logit > logit(d)` (on x86-64; `benches/burn_peer/`).
//!
//! The same through a `HostModel` (one state, the grid, and its construction), with the widest lanes
//! the processor has and, for the ratio, the narrower ones (`HostModel::with_host_lanes`).
//!
//! `cargo bench -p pucl-core --bench is_feasible`

#[path = "../tests/common/random_mlp.rs"]
mod random_mlp;

mod common;

// The burn peer: pucl-core depends on burn (as a dev-dependency) on x86-64 only, so that its tests
// built for AArch64 and run under QEMU (`scripts/test.sh`) need not build burn.
#[cfg(target_arch = "x86_64")]
mod burn_peer;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use pucl_core::{ConstraintModel, HostLanes, HostModel, StateError};
use random_mlp::{RandomMlp, Rng};
use std::hint::black_box;

static OBSTACLE: &[u8] = &common::OBSTACLE.0;
static OBSTACLE_F32: &[u8] = include_bytes!("../../models/point-obstacle-f32.pucl");
static CIRCLE: &[u8] = &common::CIRCLE.0;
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
    #[cfg(target_arch = "x86_64")]
    burn_peer::forward(c, OBSTACLE_F32, &states, &grid);
    #[cfg(not(target_arch = "x86_64"))]
    eprintln!("burn peer: built on x86-64 only (pucl-core's dev-dependency on burn is x86-64's)");
    c.bench_function("from_bytes int8 3-16-16-1", |b| {
        b.iter(|| black_box(ConstraintModel::from_bytes(black_box(&int8)).is_ok()))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
