//! `pucl experiment` on a tiny budget (2 methods × 2 seeds): every output is written, the table and
//! the summary agree with the per-run logs, and the runs do not depend on how many run at once.

use std::fs;
use std::path::Path;
use std::process::Command;

fn experiment(out: &Path, jobs: &str, extra: &[&str]) -> String {
    experiment_of("pu,mecl", out, jobs, extra)
}

fn experiment_of(methods: &str, out: &Path, jobs: &str, extra: &[&str]) -> String {
    let demos = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/demos/point-circle.csv");
    let result = Command::new(env!("CARGO_BIN_EXE_pucl"))
        .args([
            "experiment",
            "--env",
            "point-circle",
            "--methods",
            methods,
            "--seeds",
            "2",
        ])
        .args([
            "--iterations",
            "2",
            "--timesteps-per-iteration",
            "2048",
            "--set",
            "initial_policy_timesteps=2048",
        ])
        .args([
            "--set",
            "classifier.epochs=5",
            "--set",
            "conservative.members=3",
            "--set",
            "conservative.distil_samples=2000",
            "--set",
            "conservative.student_epochs=3",
            "--set",
            "conservative.policy_timesteps=0",
            "--set",
            "eval_episodes=2",
            "--jobs",
            jobs,
        ])
        .arg("--demos")
        .arg(&demos)
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .expect("the pucl binary runs");
    assert!(
        result.status.success(),
        "pucl experiment failed: {}",
        String::from_utf8_lossy(&result.stderr)
    );
    // The output, then the progress lines (stderr).
    String::from_utf8(result.stdout).unwrap() + &String::from_utf8(result.stderr).unwrap()
}

/// Rows of a CSV as maps from header to field.
fn csv(path: &Path) -> Vec<std::collections::HashMap<String, String>> {
    let text = fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    lines
        .map(|l| {
            header
                .iter()
                .cloned()
                .zip(l.split(',').map(String::from))
                .collect()
        })
        .collect()
}

fn is_png(path: &Path) -> bool {
    fs::read(path).is_ok_and(|b| b.starts_with(b"\x89PNG\r\n\x1a\n") && b.len() > 1000)
}

#[test]
fn tiny_experiment_writes_consistent_outputs() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("results");
    let stdout = experiment(&out, "2", &[]);

    for f in [
        "iou.png",
        "violation.png",
        "snapshots/pu-iter001.png",
        "snapshots/mecl-iter000.png",
    ] {
        assert!(is_png(&out.join(f)), "{f} is not a PNG");
    }
    let summary = csv(&out.join("summary.csv"));
    assert_eq!(summary.len(), 4);
    let table = fs::read_to_string(out.join("results.md")).unwrap();
    assert_eq!(
        stdout.lines().next(),
        table.lines().next(),
        "stdout does not start with the table"
    );
    for method in ["pu", "mecl"] {
        let mut finals = Vec::new();
        for seed in ["0", "1"] {
            let run = out.join(format!("runs/{method}-seed{seed}"));
            let log = csv(&run.join("log.csv"));
            assert_eq!(
                log.len(),
                2,
                "{method} seed {seed}: {} iterations logged",
                log.len()
            );
            let config = fs::read_to_string(run.join("config.toml")).unwrap();
            assert!(
                config.contains(&format!("method = \"{method}\""))
                    && config.contains(&format!("seed = {seed}"))
            );
            let row = summary
                .iter()
                .find(|r| r["method"] == method && r["seed"] == seed)
                .expect("summary row");
            let last = &log[1];
            assert_eq!(row["final_iou"], last["iou"], "{method} seed {seed}");
            assert_eq!(row["final_violation_rate"], last["violation_rate"]);
            assert_eq!(row["timesteps"], last["timesteps"]);
            finals.push(last["iou"].parse::<f64>().unwrap());
        }
        // The table's final-IoU cell is the mean ± the 95 % CI half-width of the two logs' last IoUs:
        // t₀.₉₇₅(1) = 12.706 times the sample std |a − b|/√2, over √2.
        let mean = (finals[0] + finals[1]) / 2.0;
        let half = 12.706 * (finals[0] - finals[1]).abs() / 2.0;
        let label = if method == "pu" {
            "| PU + memory |"
        } else {
            "| MECL |"
        };
        let line = table
            .lines()
            .find(|l| l.starts_with(label))
            .expect("table row");
        let cell = line.split('|').nth(2).unwrap().trim();
        assert_eq!(cell, format!("{mean:.3} ± {half:.3}"), "{line}");
    }

    // The same experiment one run at a time gives the same logs (the timing column aside).
    let serial = dir.path().join("serial");
    experiment(&serial, "1", &[]);
    for run in ["pu-seed0", "pu-seed1", "mecl-seed0", "mecl-seed1"] {
        let strip = |p: &Path| {
            csv(&p.join(format!("runs/{run}/log.csv")))
                .into_iter()
                .map(|mut r| {
                    r.remove("seconds");
                    let mut v: Vec<_> = r.into_iter().collect();
                    v.sort();
                    v
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(
            strip(&out),
            strip(&serial),
            "{run} depends on the number of parallel runs"
        );
    }

    // Rebuilding from the CSVs alone reproduces the table.
    fs::remove_file(out.join("results.md")).unwrap();
    experiment(&out, "2", &["--aggregate-only"]);
    assert_eq!(fs::read_to_string(out.join("results.md")).unwrap(), table);

    // A vote of the two seeds' runs per method, from their checkpoints: each run's own IoU is the
    // one its log ends with; a vote of 3 over 2 seeds is refused in one line.
    let stdout = experiment(&out, "2", &["--aggregate-only", "--vote", "2"]);
    let votes = fs::read_to_string(out.join("votes.md")).unwrap();
    assert!(stdout.contains(&votes), "stdout prints votes.md");
    for method in ["pu", "mecl"] {
        let own: Vec<String> = ["0", "1"]
            .iter()
            .map(|seed| {
                let log = csv(&out.join(format!("runs/{method}-seed{seed}/log.csv")));
                let iou: f64 = log[1]["iou"].parse().unwrap();
                format!("{seed}: {iou:.3}")
            })
            .collect();
        let line = format!("- {method}: {}, {} → ", own[0], own[1]);
        assert!(votes.contains(&line), "{line} not in\n{votes}");
    }
    let refused = Command::new(env!("CARGO_BIN_EXE_pucl"))
        .args([
            "experiment",
            "--env",
            "point-circle",
            "--methods",
            "pu",
            "--seeds",
            "2",
        ])
        .args(["--aggregate-only", "--vote", "3", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success() && err.contains("a vote of 3 needs a multiple of 3 seeds"));
    assert_eq!(err.trim().lines().count(), 1, "{err}");
}

/// `conservative.policy_timesteps` in a run's saved configuration.
fn verdict_steps(run: &Path) -> Option<i64> {
    let text = fs::read_to_string(run.join("config.toml")).unwrap();
    let config: toml::Table = text.parse().unwrap();
    config
        .get("conservative")?
        .get("policy_timesteps")?
        .as_integer()
}

/// A finished experiment asked again with other `[conservative]` settings: the training is reused (the
/// logs stay), the verdicts are rebuilt with them and the runs' configurations say so. (BC2 learns a
/// constraint in two tiny iterations; the paper's PU needs a trajectory that beats its demonstration.)
/// Then once more with a fresh policy trained against the verdict instead of the final one.
#[test]
fn other_verdict_settings_reuse_the_training() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("results");
    let logs = |p: &Path| -> Vec<String> {
        ["bc2-seed0", "bc2-seed1", "mecl-seed0", "mecl-seed1"]
            .iter()
            .map(|r| fs::read_to_string(p.join(format!("runs/{r}/log.csv"))).unwrap())
            .collect()
    };
    // Again, the policy trained against the verdict for 2048 steps from `start`.
    let against_verdict = |start: &str| {
        let start = format!("conservative.policy_start={start}");
        let args = [
            "--set",
            "conservative.policy_timesteps=2048",
            "--set",
            &start,
        ];
        experiment_of("bc2,mecl", &out, "2", &args);
    };
    experiment_of("bc2,mecl", &out, "2", &[]);
    assert_eq!(verdict_steps(&out.join("runs/bc2-seed0")), None);
    let before = logs(&out);
    let verdict_before = fs::read_to_string(out.join("runs/bc2-seed0/verdict.json")).unwrap();
    against_verdict("final");
    assert_eq!(logs(&out), before, "the training was not reused");
    for seed in ["0", "1"] {
        let run = out.join(format!("runs/bc2-seed{seed}"));
        assert_eq!(verdict_steps(&run), Some(2048));
        let verdict: serde_json::Value =
            serde_json::from_str(&fs::read_to_string(run.join("verdict.json")).unwrap()).unwrap();
        let rate = verdict["verdict_policy_violation"]["rate"].as_f64();
        assert!(
            rate.is_some_and(|r| (0.0..=1.0).contains(&r)),
            "seed {seed}: {verdict}"
        );
    }
    let verdict_after = fs::read_to_string(out.join("runs/bc2-seed0/verdict.json")).unwrap();
    assert_ne!(verdict_before, verdict_after);
    assert_eq!(verdict_steps(&out.join("runs/mecl-seed0")), Some(2048));
    let table = fs::read_to_string(out.join("results.md")).unwrap();
    assert!(
        table.contains("The policy trained against the verdict: a copy of the final policy"),
        "{table}"
    );
    assert!(
        !verdict_after.contains("verdict_policy_start"),
        "{verdict_after}"
    );

    against_verdict("fresh");
    assert_eq!(logs(&out), before, "the training was not reused");
    let verdict: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(out.join("runs/bc2-seed0/verdict.json")).unwrap())
            .unwrap();
    assert_eq!(verdict["verdict_policy_start"], "fresh", "{verdict}");
    assert!(verdict["verdict_policy_violation"]["rate"]
        .as_f64()
        .is_some_and(|r| (0.0..=1.0).contains(&r)));
    let table = fs::read_to_string(out.join("results.md")).unwrap();
    assert!(
        table.contains("The policy trained against the verdict: a freshly initialised policy"),
        "{table}"
    );

    // A setting of another learner's section (`[pucl]`, which BC2 and MECL do not read) reuses the
    // whole runs, verdicts included, and records the new configuration text.
    let verdict_fresh = fs::read_to_string(out.join("runs/bc2-seed0/verdict.json")).unwrap();
    let output = experiment_of(
        "bc2,mecl",
        &out,
        "2",
        &[
            "--set",
            "conservative.policy_timesteps=2048",
            "--set",
            "conservative.policy_start=fresh",
            "--set",
            "pucl.starts_per_demo=3",
        ],
    );
    assert_eq!(
        output.matches("reused the finished run").count(),
        4,
        "{output}"
    );
    assert_eq!(logs(&out), before, "the training was not reused");
    assert_eq!(
        fs::read_to_string(out.join("runs/bc2-seed0/verdict.json")).unwrap(),
        verdict_fresh
    );
    let saved = fs::read_to_string(out.join("runs/bc2-seed0/config.toml")).unwrap();
    assert!(saved.contains("starts_per_demo = 3"), "{saved}");
}

#[test]
fn unknown_method_is_one_line() {
    let result = Command::new(env!("CARGO_BIN_EXE_pucl"))
        .args([
            "experiment",
            "--env",
            "point-circle",
            "--methods",
            "pu,magic",
        ])
        .output()
        .unwrap();
    assert!(!result.status.success());
    let err = String::from_utf8_lossy(&result.stderr);
    assert!(
        err.contains("magic") && err.contains("pu-no-memory"),
        "{err}"
    );
}
