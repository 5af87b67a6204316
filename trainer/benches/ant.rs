//! MuJoCo Ant-Wall: environment steps per second (single steps and a parallel batch of 16 copies)
//! and PPO steps per second (rollout + update with the Ant-Wall PPO settings, 64,64 networks).
//!
//! `cargo bench -p pucl-trainer --features mujoco --bench ant`
//!
//! After criterion's groups, a summary line per measurement is printed with the machine's load
//! (`/proc/loadavg`), so the PPO rate can be read beside the environment's own rate: the env rate is
//! what stepping 16 copies in parallel allows (the PPO rate's ceiling), the rollout rate adds the
//! policy's forward passes and action sampling, and the rest of PPO's time is the update.

use criterion::{criterion_group, Criterion, Throughput};
use pucl_trainer::env::ant::AntWall;
use pucl_trainer::env::Environment;
use pucl_trainer::{Ppo, TrueCost};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::{Duration, Instant};

/// The trainer's allocator (`backend::Allocator`: faster for burn's per-op buffers).
#[global_allocator]
static ALLOCATOR: pucl_trainer::backend::Allocator = pucl_trainer::backend::Allocator;

const COPIES: usize = 16;

/// The environment, `COPIES` reset states, random actions for them and the random stream that drew
/// them (seed 0).
fn setup() -> (AntWall, Vec<f32>, Vec<f32>, ChaCha8Rng) {
    let env = AntWall::new().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let states: Vec<f32> = (0..COPIES).flat_map(|_| env.reset(&mut rng)).collect();
    let actions: Vec<f32> = (0..COPIES * 8)
        .map(|_| rng.random_range(-1.0f32..1.0))
        .collect();
    (env, states, actions, rng)
}

fn env_steps(c: &mut Criterion) {
    let (env, states, actions, _) = setup();
    let mut group = c.benchmark_group("ant-wall-env");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(3))
        .warm_up_time(Duration::from_secs(1));
    group.throughput(Throughput::Elements(1));
    group.bench_function("one step (5 x mj_step)", |b| {
        b.iter(|| env.step(&states[..29], &actions[..8]))
    });
    group.throughput(Throughput::Elements(COPIES as u64));
    group.bench_function("16 copies, parallel step_batch", |b| {
        b.iter(|| env.step_batch(&states, &actions))
    });
    group.finish();
}

fn agent(env: &AntWall) -> (Ppo, usize) {
    let config = pucl_trainer::config::TrainConfig::builtin("ant-wall")
        .unwrap()
        .ppo;
    let batch = config.n_envs * config.n_steps;
    let mut agent = Ppo::new(config, env, 0);
    agent.learn(env, &TrueCost, batch); // warm-up
    (agent, batch)
}

fn ppo_steps(c: &mut Criterion) {
    let env = AntWall::new().unwrap();
    let (mut agent, batch) = agent(&env);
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

fn load() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "unknown".into())
}

/// Times `f` (which does `steps` environment steps) in rounds over about `seconds`: the median
/// rate of the rounds (the machine is shared; the median is less lucky than the best round).
fn rate(seconds: f64, steps: usize, mut f: impl FnMut()) -> f64 {
    f();
    let started = Instant::now();
    let mut rates = Vec::new();
    while started.elapsed().as_secs_f64() < seconds || rates.len() < 3 {
        let t = Instant::now();
        f();
        rates.push(steps as f64 / t.elapsed().as_secs_f64());
    }
    rates.sort_by(f64::total_cmp);
    rates[rates.len() / 2]
}

/// The summary: env steps/s (16 parallel copies), policy rollout steps/s (forward + sampling +
/// env, no update) and PPO steps/s (rollout + update), each the median of several rounds.
fn summary() {
    let (env, states, actions, mut rng) = setup();
    let before = load();
    let env_rate = rate(5.0, 50 * COPIES, || {
        for _ in 0..50 {
            std::hint::black_box(env.step_batch(&states, &actions));
        }
    });
    let (mut agent, batch) = agent(&env);
    let n_steps = agent.config().n_steps;
    let starts: Vec<Vec<f32>> = (0..COPIES).map(|_| env.reset(&mut rng)).collect();
    let rollout_rate = rate(10.0, COPIES * n_steps, || {
        let mut r = ChaCha8Rng::seed_from_u64(1);
        std::hint::black_box(agent.rollout(&env, &starts, n_steps, false, &mut r));
    });
    let ppo_rate = rate(20.0, batch, || {
        agent.learn(&env, &TrueCost, batch);
    });
    let threads = rayon::current_num_threads();
    println!();
    println!(
        "ant-wall summary ({threads} rayon threads; load average before {before}, after {}):",
        load()
    );
    println!("  environment, 16 copies in parallel:   {env_rate:8.0} steps/s");
    println!("  policy rollout (forward + env):       {rollout_rate:8.0} steps/s");
    println!("  PPO (rollout + update, 4096 a round): {ppo_rate:8.0} steps/s");
}

criterion_group!(benches, env_steps, ppo_steps);

fn main() {
    // PUCL_BENCH_SUMMARY_ONLY=1: only the summary (quick comparisons).
    if std::env::var_os("PUCL_BENCH_SUMMARY_ONLY").is_none() {
        benches();
    }
    summary();
    Criterion::default().configure_from_args().final_summary();
}
