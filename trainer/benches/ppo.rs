//! PPO environment steps per second (rollout + update) on Point-Circle with 16,16 networks.
//!
//! One measured iteration is one `learn` call of one rollout: 8 envs × 256 steps = 2048 steps,
//! then 10 epochs of 64-sample minibatches (the defaults of `PpoConfig`, matching
//! `benchmarks/sb3_ppo.py`). Criterion reports the throughput in elements (= env steps) per second.
//!
//! `cargo bench -p pucl-trainer --bench ppo` (add `--features backend-ndarray` for the other backend).

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use pucl_trainer::env::PointCircle;
use pucl_trainer::{backend, Ppo, PpoConfig, TrueCost};
use std::time::Duration;

/// The trainer's allocator (`backend::Allocator`: faster for burn's per-op buffers).
#[global_allocator]
static ALLOCATOR: pucl_trainer::backend::Allocator = pucl_trainer::backend::Allocator;

fn ppo_steps(c: &mut Criterion) {
    let env = PointCircle;
    let config = PpoConfig::default();
    let batch = config.n_envs * config.n_steps;
    let mut agent = Ppo::new(config, &env, 0);
    agent.learn(&env, &TrueCost, batch); // warm-up
    let mut group = c.benchmark_group(format!("ppo-point-circle-16x16-{}", backend::NAME));
    group.throughput(Throughput::Elements(batch as u64));
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(15))
        .warm_up_time(Duration::from_secs(2));
    group.bench_function("rollout+update 2048 steps", |b| {
        b.iter(|| agent.learn(&env, &TrueCost, batch))
    });
    group.finish();

    // Rollout alone (inference + environment), for the breakdown in the README.
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(1);
    let starts: Vec<Vec<f32>> = (0..8).map(|i| vec![i as f32 * 0.5, 0.0, 0.0]).collect();
    let mut group = c.benchmark_group(format!("ppo-rollout-point-circle-{}", backend::NAME));
    group.throughput(Throughput::Elements(8 * 256));
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(5));
    group.bench_function("8 x 256 stochastic steps", |b| {
        b.iter(|| agent.rollout(&env, &starts, 256, false, &mut rng))
    });
    group.finish();
}

criterion_group!(benches, ppo_steps);
criterion_main!(benches);
