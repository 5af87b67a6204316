//! The firmware's closed loops on the host, with any model files: a quick check of a freshly trained
//! model before it is flashed (the same code `firmware-example` runs under QEMU).
//!
//! `cargo run -p pucl-tests --example loops -- [CIRCLE.pucl] [OBSTACLE.pucl]`
//! (defaults: `models/point-circle.pucl`, `models/point-obstacle.pucl`). Prints one line per loop,
//! filtered and unfiltered, as the firmware does, then every filtered state that violates the true
//! constraint (`violation x y ψ`); exits non-zero if a file does not load.

#[path = "../../firmware-example/src/loops.rs"]
#[allow(dead_code)]
mod loops;

use loops::{LoopLine, Scenario};
use pucl_core::ConstraintModel;
use std::fmt::Write as _;
use std::io::Write as _;
use std::process::ExitCode;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let circle = args
        .first()
        .map_or("models/point-circle.pucl", String::as_str);
    let obstacle = args
        .get(1)
        .map_or("models/point-obstacle.pucl", String::as_str);
    let mut out = String::new();
    for (name, scenario, path) in [
        ("circle", Scenario::Circle, circle),
        ("obstacle", Scenario::Obstacle, obstacle),
    ] {
        let bytes = match std::fs::read(path) {
            Ok(b) => b,
            Err(e) => {
                eprintln!("loops: cannot read '{path}': {e}");
                return ExitCode::FAILURE;
            }
        };
        let model = match ConstraintModel::from_bytes(&bytes) {
            Ok(m) => m,
            Err(e) => {
                eprintln!("loops: '{path}' does not load: {e}");
                return ExitCode::FAILURE;
            }
        };
        let mut violating = Vec::new();
        let filtered = loops::run_observed(scenario, Some(&model), |s| {
            if scenario.violates(s[0], s[1]) {
                violating.push(*s);
            }
        });
        let unfiltered = loops::run(scenario, None);
        let line = LoopLine {
            name,
            filtered: &filtered,
            unfiltered: &unfiltered,
        };
        let _ = writeln!(out, "{line} ({path})");
        for s in violating {
            let _ = writeln!(out, "violation {:.4} {:.4} {:.4}", s[0], s[1], s[2]);
        }
    }
    // A closed pipe (`| head`) is not an error of the loops.
    let _ = std::io::stdout().lock().write_all(out.as_bytes());
    ExitCode::SUCCESS
}
