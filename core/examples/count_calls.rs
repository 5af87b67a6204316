//! Calls the verdict of a shipped model `N` times, for instruction counts under an emulator
//! (`scripts/instructions.sh`: the count with `N` calls less the count with none, over `N`).
//!
//! `count_calls <pc|po> <one|core|batch> <N>`: `one` is [`HostModel::is_feasible`] on 1,024 random
//! states in turn, `core` the same with [`ConstraintModel::is_feasible`] (no decoded table), `batch`
//! [`HostModel::is_feasible_batch`] over a 64 × 64 grid of states, `N` times. Prints the number of
//! feasible verdicts (so that nothing is optimised away) and the lanes used.

#[path = "../benches/common/mod.rs"]
mod common;

use std::hint::black_box;

use pucl_core::{ConstraintModel, HostModel};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (Some(model), Some(mode), Some(n)) = (args.get(1), args.get(2), args.get(3)) else {
        eprintln!("usage: count_calls <pc|po> <one|core|batch> <N>");
        std::process::exit(2);
    };
    let Ok(n) = n.parse::<usize>() else {
        eprintln!("count_calls: N must be a count, not '{n}'");
        std::process::exit(2);
    };
    let bytes = if model == "pc" {
        &common::CIRCLE.0
    } else {
        &common::OBSTACLE.0
    };
    let m = ConstraintModel::from_bytes(bytes).expect("the shipped model loads");
    assert!(
        m.reads_words_in_place(),
        "the fixed kernel is the one counted"
    );
    let host = HostModel::new(&m);
    let (states, grid) = (common::random_states(), common::grid());
    let mut out = vec![false; 64 * 64];
    let mut feasible = 0usize;
    match mode.as_str() {
        "one" => {
            for i in 0..n {
                feasible += usize::from(black_box(host.is_feasible(black_box(&states[i & 1023]))));
            }
        }
        "core" => {
            for i in 0..n {
                feasible += usize::from(black_box(m.is_feasible(black_box(&states[i & 1023]))));
            }
        }
        "batch" => {
            for _ in 0..n {
                host.is_feasible_batch(black_box(&grid), &mut out)
                    .expect("lengths match");
                feasible += out.iter().filter(|&&v| v).count();
            }
        }
        other => {
            eprintln!("count_calls: mode must be one, core or batch, not '{other}'");
            std::process::exit(2);
        }
    }
    println!("{feasible} feasible, lanes {:?}", host.lanes());
}
