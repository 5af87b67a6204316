//! MuJoCo Ant-Wall: environment steps per second (single steps and a parallel batch of 16 copies)
//! and PPO steps per second (rollout + update with the Ant-Wall PPO settings, 64,64 networks).
//!
//! `cargo bench -p pucl-trainer --features mujoco --bench ant`

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use pucl_trainer::env::ant::AntWall;
use pucl_trainer::env::Environment;
use pucl_trainer::{Ppo, TrueCost};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Duration;

fn env_steps(c: &mut Criterion) {
    let env = AntWall::new().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let n = 16;
    let states: Vec<f32> = (0..n).flat_map(|_| env.reset(&mut rng)).collect();
    let actions: Vec<f32> = (0..n * 8).map(|_| rng.random_range(-1.0f32..1.0)).collect();
    let mut group = c.benchmark_group("ant-wall-env");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(3))
        .warm_up_time(Duration::from_secs(1));
    group.throughput(Throughput::Elements(1));
    group.bench_function("one step (5 x mj_step)", |b| {
        b.iter(|| env.step(&states[..29], &actions[..8]))
    });
    group.throughput(Throughput::Elements(n as u64));
    group.bench_function("16 copies, parallel step_batch", |b| {
        b.iter(|| env.step_batch(&states, &actions))
    });
    group.finish();
}

fn ppo_steps(c: &mut Criterion) {
    let env = AntWall::new().unwrap();
    let config = pucl_trainer::config::TrainConfig::builtin("ant-wall")
        .unwrap()
        .ppo;
    let batch = config.n_envs * config.n_steps;
    let mut agent = Ppo::new(config, &env, 0);
    agent.learn(&env, &TrueCost, batch); // warm-up
    let mut group = c.benchmark_group("ppo-ant-wall-64x64");
    group.throughput(Throughput::Elements(batch as u64));
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(10))
        .warm_up_time(Duration::from_secs(1));
    group.bench_function("rollout+update 4096 steps", |b| {
        b.iter(|| agent.learn(&env, &TrueCost, batch))
    });
    group.finish();
}

criterion_group!(benches, env_steps, ppo_steps);
criterion_main!(benches);
