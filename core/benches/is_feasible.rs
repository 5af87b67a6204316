//! `is_feasible` of a 3→16→16→1 LeakyReLU model, int8 and f32.
//!
//! `cargo bench -p pucl-core --bench is_feasible`

#[path = "../tests/common/random_mlp.rs"]
mod random_mlp;

use criterion::{criterion_group, criterion_main, Criterion};
use pucl_core::ConstraintModel;
use random_mlp::{RandomMlp, Rng};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let mlp = RandomMlp::new(42, 3, &[16, 16], 0.01, 0.3);
    let (int8, f32_bytes) = mlp.encode(&mlp.calibration(7, 2000));
    let mut rng = Rng(3);
    let states: Vec<[f32; 3]> = (0..1024)
        .map(|_| {
            [
                rng.uniform(-10.0, 10.0),
                rng.uniform(-10.0, 10.0),
                rng.uniform(-10.0, 10.0),
            ]
        })
        .collect();
    for (name, bytes) in [("int8 3-16-16-1", &int8), ("f32 3-16-16-1", &f32_bytes)] {
        let model = ConstraintModel::from_bytes(bytes).expect("loads");
        let mut k = 0usize;
        c.bench_function(&format!("is_feasible {name}"), |b| {
            b.iter(|| {
                k = (k + 1) & 1023;
                black_box(model.is_feasible(black_box(&states[k])))
            })
        });
    }
    c.bench_function("from_bytes int8 3-16-16-1", |b| {
        b.iter(|| black_box(ConstraintModel::from_bytes(black_box(&int8)).is_ok()))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
