//! The firmware example (issues 5 and 13): its test model, its closed loops on the host, and the firmware
//! itself built for the Cortex-M4F and the Cortex-M0 and run under QEMU by `firmware-example/run.sh`,
//! including the boot-time signature verification and a boot with a corrupted signature that must be
//! refused.
//!
//! The firmware test needs `qemu-system-arm` and the rustup targets `thumbv7em-none-eabihf` and
//! `thumbv6m-none-eabi` (`scripts/install-deps.sh` installs them). Without them it FAILS; set
//! `PUCL_SKIP_FIRMWARE=1` to skip it deliberately.

#[path = "../../firmware-example/src/loops.rs"]
#[allow(dead_code)]
mod loops;
#[path = "../../firmware-example/tools/obstacle_test_model.rs"]
#[allow(dead_code)]
mod obstacle_test_model;

use std::path::{Path, PathBuf};
use std::process::Command;

use loops::{LoopLine, Scenario};
use pucl_core::robot::{circle, obstacle};
use pucl_core::ConstraintModel;

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ lives in the repository root")
        .to_path_buf()
}

fn read(rel: &str) -> Vec<u8> {
    let path = repo_root().join(rel);
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// pucl-core's hand-made Point-Circle test model (the firmware embeds the trained `models/point-circle.pucl`;
/// `firmware-example/build.rs` can switch back to this one).
const CIRCLE_MODEL: &str = "core/tests/data/circle-handmade.pucl";

#[test]
fn obstacle_test_model_is_up_to_date() {
    let fresh = obstacle_test_model::encode();
    let path = repo_root().join(obstacle_test_model::PATH);
    if std::env::var_os("PUCL_REGENERATE_TEST_MODELS").is_some_and(|v| v == "1") {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, &fresh).unwrap();
        eprintln!("wrote {} ({} bytes)", path.display(), fresh.len());
    }
    let committed = std::fs::read(&path).unwrap_or_else(|e| {
        panic!("{}: {e} (regenerate with PUCL_REGENERATE_TEST_MODELS=1 cargo test -p pucl-tests --test firmware obstacle_test_model)", path.display())
    });
    assert!(
        committed == fresh,
        "{} differs from a fresh encoding of firmware-example/tools/obstacle_test_model.rs; regenerate with \
         PUCL_REGENERATE_TEST_MODELS=1 cargo test -p pucl-tests --test firmware obstacle_test_model",
        path.display()
    );
}

#[test]
fn obstacle_test_model_approximates_the_obstacle_conservatively() {
    let bytes = obstacle_test_model::encode();
    let model = ConstraintModel::from_bytes(&bytes).expect("loads");
    assert_eq!(model.env(), "point-obstacle");
    assert_eq!(model.inputs(), &[0, 1]);
    let shapes: Vec<_> = (0..model.layer_count())
        .map(|i| model.layer_shape(i).unwrap())
        .map(|(i, o, _)| (i, o))
        .collect();
    assert_eq!(
        shapes,
        [(2, 16), (16, 16), (16, 1)],
        "the paper's Point-Obstacle shape 2→16→16→1"
    );
    // The IoU recorded in the file is the one measured here.
    let iou = obstacle_test_model::iou(&model);
    assert!(iou >= 0.85, "int8 IoU {iou} on the Point-Obstacle grid");
    assert_eq!(model.quant_iou(), iou);
    assert!(
        model.float_iou() >= 0.85 && model.agreement() >= 0.99,
        "{} {}",
        model.float_iou(),
        model.agreement()
    );
    // Conservative: no truly infeasible state is called feasible, on a grid finer than the IoU grid over
    // the whole calibrated region.
    for i in 0..=900 {
        for j in 0..=450 {
            let s = [-2.0 + 0.01 * i as f32, -7.0 + 0.04 * j as f32, 0.3];
            if obstacle::infeasible(s[0], s[1]) {
                assert!(
                    !model.is_feasible(&s),
                    "truly infeasible {s:?} is feasible for the model"
                );
            }
        }
    }
    // Far from the obstacle everything is feasible.
    for s in [
        [0.0, 10.0, 0.0],
        [6.0, -5.0, 0.0],
        [-1.5, -6.0, 0.0],
        [6.5, 3.0, 0.0],
    ] {
        assert!(model.is_feasible(&s), "{s:?}");
    }
}

/// The loops the firmware runs, run here on the host with the same code and models.
fn host_loops(circle_bytes: &[u8], obstacle_bytes: &[u8]) -> Vec<String> {
    let circle = ConstraintModel::from_bytes(circle_bytes).expect("circle model loads");
    let obstacle = ConstraintModel::from_bytes(obstacle_bytes).expect("obstacle model loads");
    [
        ("circle", Scenario::Circle, &circle),
        ("obstacle", Scenario::Obstacle, &obstacle),
    ]
    .into_iter()
    .map(|(name, scenario, model)| {
        let filtered = loops::run(scenario, Some(model));
        let unfiltered = loops::run(scenario, None);
        LoopLine {
            name,
            filtered: &filtered,
            unfiltered: &unfiltered,
        }
        .to_string()
    })
    .collect()
}

#[test]
fn closed_loops_keep_the_true_constraint_where_the_nominal_controller_violates_it() {
    let circle_bytes = read(CIRCLE_MODEL);
    let circle = ConstraintModel::from_bytes(&circle_bytes).unwrap();
    let obstacle_bytes = obstacle_test_model::encode();
    let obstacle = ConstraintModel::from_bytes(&obstacle_bytes).unwrap();

    let nominal = loops::run(Scenario::Circle, None);
    assert!(
        nominal.violations > 0,
        "the nominal circle follower must cross x = ±6: {nominal:?}"
    );
    let r = loops::run(Scenario::Circle, Some(&circle));
    assert_eq!(r.violations, 0, "{r:?}");
    assert!(
        r.success && r.progress >= 1.0,
        "the filtered robot keeps circling: {r:?}"
    );
    assert!(
        r.interventions > 0 && r.steps == loops::CIRCLE_STEPS,
        "{r:?}"
    );
    assert!(r.model_calls >= r.steps, "{r:?}");

    let nominal = loops::run(Scenario::Obstacle, None);
    assert!(
        nominal.violations > 0,
        "the straight-to-goal controller must cross the obstacle: {nominal:?}"
    );
    let r = loops::run(Scenario::Obstacle, Some(&obstacle));
    assert_eq!(r.violations, 0, "{r:?}");
    assert!(r.success, "the filtered robot reaches the goal: {r:?}");
    assert!(r.interventions > 0, "{r:?}");

    // Re-check every visited state against the truth, independently of the loops' own counts.
    for (scenario, model) in [(Scenario::Circle, &circle), (Scenario::Obstacle, &obstacle)] {
        let mut visited = Vec::new();
        let r = loops::run_observed(scenario, Some(model), |s| visited.push(*s));
        assert_eq!(visited.len() as u32, r.steps);
        for s in &visited {
            let truly_infeasible = match scenario {
                Scenario::Circle => circle::infeasible(s[0], s[1]),
                Scenario::Obstacle => obstacle::infeasible(s[0], s[1]),
            };
            assert!(!truly_infeasible, "{scenario:?}: visited {s:?}");
            assert!(
                model.is_feasible(s),
                "{scenario:?}: visited {s:?}, infeasible for the model"
            );
        }
        if scenario == Scenario::Obstacle {
            let last = visited.last().unwrap();
            assert!(obstacle::distance_to_goal(last[0], last[1]) <= obstacle::GOAL_RADIUS);
        }
    }
}

/// The trained models the firmware embeds, used bare (the conservative verdict `pucl train` exports; no
/// margin of the firmware's own): no true violation in either loop, the Point-Obstacle robot reaches
/// the goal and the Point-Circle robot keeps circling.
#[test]
fn trained_models_used_bare() {
    let circle_bytes = read("models/point-circle.pucl");
    let obstacle_bytes = read("models/point-obstacle.pucl");
    let circle = ConstraintModel::from_bytes(&circle_bytes).unwrap();
    let obstacle = ConstraintModel::from_bytes(&obstacle_bytes).unwrap();

    let mut visited = Vec::new();
    let r = loops::run_observed(Scenario::Obstacle, Some(&obstacle), |s| visited.push(*s));
    assert_eq!(r.violations, 0, "{r:?}");
    assert!(r.success && r.interventions > 0, "{r:?}");
    assert!(visited
        .iter()
        .all(|s| !Scenario::Obstacle.violates(s[0], s[1])));
    let last = visited.last().unwrap();
    assert!(obstacle::distance_to_goal(last[0], last[1]) <= obstacle::GOAL_RADIUS);

    let mut visited = Vec::new();
    let r = loops::run_observed(Scenario::Circle, Some(&circle), |s| visited.push(*s));
    let nominal = loops::run(Scenario::Circle, None);
    assert!(nominal.violations > 0, "{nominal:?}");
    assert!(
        r.success && r.steps == loops::CIRCLE_STEPS,
        "the filtered robot keeps circling: {r:?}"
    );
    assert_eq!(r.violations, 0, "{r:?}");
    assert!(visited
        .iter()
        .all(|s| !Scenario::Circle.violates(s[0], s[1])));
}

#[test]
fn candidates_are_ordered_by_distance_to_the_nominal_turn() {
    let c = loops::candidates(0.1, 0);
    assert_eq!(c.len(), 26);
    assert!(
        !c.contains(&loops::FALLBACK),
        "stop is the fallback, not a candidate"
    );
    assert_eq!(&c[..3], &[[0.25, 0.125], [0.25, 0.0625], [0.25, 0.1875]]);
    assert_eq!(c[8], [0.25, -0.25]);
    assert_eq!(c[9], [0.125, 0.125]);
    assert_eq!(c[17], [0.125, -0.25]);
    assert_eq!(&c[18..20], &[[0.0, 0.125], [0.0, 0.0625]]);
    // While escaping to the right, turning in place goes right first, fastest first.
    let e = loops::candidates(0.1, -1);
    assert_eq!(
        &e[..18],
        &c[..18],
        "moving candidates do not depend on the escape direction"
    );
    assert_eq!(
        &e[18..22],
        &[[0.0, -0.25], [0.0, -0.1875], [0.0, -0.125], [0.0, -0.0625]]
    );
    assert_eq!(e[22], [0.0, 0.125]);
    let l = loops::candidates(-0.2, 1);
    assert_eq!(
        &l[18..22],
        &[[0.0, 0.25], [0.0, 0.1875], [0.0, 0.125], [0.0, 0.0625]]
    );
}

/// `key=value` from a line of tokens.
fn field<'a>(line: &'a str, key: &str) -> &'a str {
    line.split_whitespace()
        .find_map(|t| t.strip_prefix(key).and_then(|r| r.strip_prefix('=')))
        .unwrap_or_else(|| panic!("no {key}= in {line:?}"))
}

#[test]
fn firmware_runs_on_cortex_m4_and_m0_under_qemu() {
    if std::env::var_os("PUCL_SKIP_FIRMWARE").is_some_and(|v| v == "1") {
        eprintln!("PUCL_SKIP_FIRMWARE=1: firmware test skipped on request");
        return;
    }
    let qemu = Command::new("qemu-system-arm").arg("--version").output();
    assert!(
        qemu.as_ref().is_ok_and(|o| o.status.success()),
        "qemu-system-arm is not available: run scripts/install-deps.sh (apt-get install -y qemu-system-arm; \
         rustup target add thumbv7em-none-eabihf thumbv6m-none-eabi), or set PUCL_SKIP_FIRMWARE=1 to skip \
         this test deliberately"
    );

    let script = repo_root().join("firmware-example/run.sh");
    // The shipped trained models, as `run.sh` embeds them without variables (the Point-Obstacle one is
    // the measured one).
    let out = Command::new("bash")
        .arg(&script)
        .env("PUCL_CIRCLE_MODEL", "models/point-circle.pucl")
        .env("PUCL_OBSTACLE_MODEL", "models/point-obstacle.pucl")
        // The firmware's own flags come from firmware-example/.cargo/config.toml and build.rs.
        .env_remove("RUSTFLAGS")
        .env_remove("CARGO_ENCODED_RUSTFLAGS")
        .env_remove("CARGO_TARGET_DIR")
        .env_remove("CARGO_BUILD_TARGET")
        .output()
        .expect("run firmware-example/run.sh");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    println!("{stdout}");
    eprintln!("{stderr}");
    assert!(
        out.status.success(),
        "run.sh failed ({}):\n{stderr}",
        out.status
    );

    let lines: Vec<&str> = stdout.lines().collect();
    assert!(lines.len() >= 2, "run.sh printed too little");
    // The models the firmware embedded (build.rs chooses them), as it reports them at boot.
    let model_file = |name: &str| {
        let tag = format!("  m4 | MODEL {name} path=");
        let line = lines
            .iter()
            .find(|l| l.starts_with(&tag))
            .unwrap_or_else(|| panic!("no {tag:?} line"));
        let bytes = read(field(line, "path"));
        assert_eq!(
            field(line, "bytes").parse::<usize>().unwrap(),
            bytes.len(),
            "{line}"
        );
        bytes
    };
    let (circle_bytes, obstacle_bytes) = (model_file("circle"), model_file("obstacle"));
    let model_bytes = obstacle_bytes.len();
    for (line, core) in lines[lines.len() - 2..].iter().zip(["m4", "m0"]) {
        let keys: Vec<&str> = line
            .split_whitespace()
            .skip(1)
            .map(|t| t.split('=').next().unwrap())
            .collect();
        assert_eq!(
            line.split_whitespace().next(),
            Some(&*format!("{core}:")),
            "{line}"
        );
        assert_eq!(
            keys,
            [
                "instructions_per_call",
                "inference_flash_bytes",
                "model_bytes",
                "stack_bytes",
                "violations"
            ],
            "{line}"
        );
        for k in &keys {
            field(line, k)
                .parse::<u64>()
                .unwrap_or_else(|_| panic!("{k} is not a number in {line}"));
        }
        assert_eq!(field(line, "violations"), "0", "{line}");
        assert_eq!(
            field(line, "model_bytes").parse::<usize>().unwrap(),
            model_bytes,
            "{line}"
        );
        let instr: u64 = field(line, "instructions_per_call").parse().unwrap();
        assert!(
            instr > 100,
            "an is_feasible call on a 2→16→16→1 net takes more than 100 instructions: {line}"
        );
        let stack: u64 = field(line, "stack_bytes").parse().unwrap();
        assert!(stack > 0 && stack < 1024, "{line}");
    }

    // Boot-time signature verification: both models verified on both cores, its cost reported per core,
    // and a boot with a corrupted signature refused (run.sh fails otherwise; checked here too).
    for core in ["m4", "m0"] {
        let tag = format!("{core}: verify_instructions=");
        let line = lines
            .iter()
            .find(|l| l.starts_with(&tag))
            .unwrap_or_else(|| panic!("no {tag:?} line"));
        let keys: Vec<&str> = line
            .split_whitespace()
            .skip(1)
            .map(|t| t.split('=').next().unwrap())
            .collect();
        assert_eq!(
            keys,
            [
                "verify_instructions",
                "verify_code_bytes",
                "verify_stack_bytes",
                "corrupted_signature"
            ],
            "{line}"
        );
        let instr: u64 = field(line, "verify_instructions").parse().unwrap();
        assert!(
            instr > 100_000,
            "an Ed25519 verification takes more than 100,000 instructions: {line}"
        );
        for k in ["verify_code_bytes", "verify_stack_bytes"] {
            assert!(field(line, k).parse::<u64>().unwrap() > 0, "{line}");
        }
        assert_eq!(field(line, "corrupted_signature"), "refused", "{line}");
        let prefix = format!("  {core} | ");
        for name in ["circle", "obstacle"] {
            let sig = format!("SIGNATURE {name} ok ");
            assert!(
                lines
                    .iter()
                    .filter_map(|l| l.strip_prefix(&prefix))
                    .any(|l| l.starts_with(&sig)),
                "{core}: no {sig:?}"
            );
        }
        let refused = format!("  {core} | corrupt-signature | FAIL: model obstacle ");
        assert!(
            lines
                .iter()
                .any(|l| l.starts_with(&refused) && l.contains("signature check failed")),
            "{core}: no refusal"
        );
        assert!(
            !lines
                .iter()
                .any(|l| l.starts_with(&format!("  {core} | corrupt-signature | LOOP "))),
            "{core}: the corrupt-signature boot ran a loop"
        );
    }

    // The device ran the same loops as the host, with the same verdicts, bit for bit.
    let host = host_loops(&circle_bytes, &obstacle_bytes);
    let model = ConstraintModel::from_bytes(&obstacle_bytes).unwrap();
    let verdicts = loops::BENCH_STATES
        .iter()
        .enumerate()
        .fold(0u32, |v, (k, s)| v | (u32::from(model.is_feasible(s)) << k));
    for core in ["m4", "m0"] {
        let prefix = format!("  {core} | ");
        let device: Vec<&str> = lines
            .iter()
            .filter_map(|l| l.strip_prefix(&prefix))
            .filter(|l| l.starts_with("LOOP "))
            .collect();
        assert_eq!(
            device, host,
            "{core}: the device's closed loops differ from the host's"
        );
        let bench = lines
            .iter()
            .filter_map(|l| l.strip_prefix(&prefix))
            .find(|l| l.starts_with("BENCH "))
            .expect("BENCH line");
        assert_eq!(
            field(bench, "bench_verdicts"),
            format!("{verdicts:#06x}"),
            "{core}"
        );
        assert!(
            lines
                .iter()
                .any(|l| l.strip_prefix(&prefix) == Some("RESULT ok")),
            "{core}: no RESULT ok"
        );
    }
}
