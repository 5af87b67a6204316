//! The `HostModel` lanes side by side on a noisy machine: the shipped Point-Circle model decoded for
//! every kind of lanes this processor has (`HostModel::with_host_lanes`), then 200 rounds in which each
//! kind runs 20,000 one-state calls (cycling through 1,024 random states in `[-10, 10]³`) and five
//! batches of the 64 × 64 grid of the `is_feasible` bench; the kinds take turns round by round and the
//! fastest round of each is printed, so that all kinds are timed in the same minutes of the machine
//! (criterion's runs of one kind after another can land in different ones).
//!
//! `cargo bench -p pucl-core --bench lanes`

mod common;

use pucl_core::{ConstraintModel, HostLanes, HostModel};
use std::hint::black_box;
use std::time::Instant;

static CIRCLE: &[u8] = &common::CIRCLE.0;

/// Nanoseconds per call of `n` one-state verdicts.
#[inline(never)]
fn one_state(host: &HostModel<'_>, states: &[[f32; 3]], n: usize) -> f64 {
    let t = Instant::now();
    let mut k = 0usize;
    for _ in 0..n {
        k = (k + 1) % states.len();
        black_box(host.is_feasible(black_box(&states[k])));
    }
    t.elapsed().as_nanos() as f64 / n as f64
}

/// Nanoseconds per state of `n` batches of `grid`.
#[inline(never)]
fn batch(host: &HostModel<'_>, grid: &[f32], out: &mut [bool], n: usize) -> f64 {
    let t = Instant::now();
    for _ in 0..n {
        host.is_feasible_batch(black_box(grid), out)
            .expect("lengths match");
        black_box(&*out);
    }
    t.elapsed().as_nanos() as f64 / (n * out.len()) as f64
}

fn main() {
    let model = ConstraintModel::from_bytes(CIRCLE).expect("loads");
    let hosts: Vec<HostModel<'_>> = HostLanes::ALL
        .iter()
        .filter_map(|&k| HostModel::with_host_lanes(&model, k))
        .collect();
    let (states, grid) = (common::random_states(), common::grid());
    let mut out = vec![false; 64 * 64];
    let (mut single, mut batched) = (vec![f64::MAX; hosts.len()], vec![f64::MAX; hosts.len()]);
    for _ in 0..200 {
        for (i, host) in hosts.iter().enumerate() {
            single[i] = single[i].min(one_state(host, &states, 20_000));
            batched[i] = batched[i].min(batch(host, &grid, &mut out, 5));
        }
    }
    for (i, host) in hosts.iter().enumerate() {
        println!(
            "{:?}: int8 point-circle one state {:.1} ns, batch of 4,096 {:.2} ns per state (fastest of 200 rounds)",
            host.lanes(),
            single[i],
            batched[i]
        );
    }
}
