//! `pucl train` on bad input: a one-line error naming the problem, a non-zero exit, no output files.

use std::path::Path;
use std::process::Command;

use pucl_trainer::demos::Demonstrations;
use pucl_trainer::env::{Environment, PointCircle};
use pucl_trainer::trajectory::Trajectory;

fn pucl_train(dir: &Path, args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_pucl"))
        .current_dir(dir)
        .arg("train")
        .args(args)
        .output()
        .expect("the pucl binary runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn files_in(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn bad_input_fails_with_one_line_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("short.csv"), "traj,t,x,y\n0,0,1,2\n").unwrap();
    let cases: [(&[&str], &str); 8] = [
        (&["--env", "point-nowhere"], "point-nowhere"),
        (
            &["--env", "point-circle", "--set", "vote=2"],
            "vote must be odd",
        ),
        (
            &[
                "--env",
                "point-circle",
                "--set",
                "vote=3",
                "--set",
                "conservative.members=0",
            ],
            "vote must be 1 unless",
        ),
        (&["--env", "point-circle", "--set", "pu.alpah=0.1"], "alpah"),
        (
            &["--env", "point-circle", "--set", "iterations=many"],
            "iterations",
        ),
        (
            &["--env", "point-circle", "--demos", "missing.csv"],
            "missing.csv",
        ),
        (&["--env", "point-circle", "--demos", "short.csv"], "column"),
        (
            &[
                "--env",
                "point-circle",
                "--demos",
                "short.csv",
                "--out",
                "/proc/no/such/dir/m.pucl",
            ],
            "short.csv",
        ),
    ];
    for (args, needle) in cases {
        let (ok, stderr) = pucl_train(d, args);
        assert!(!ok, "{args:?} succeeded");
        let lines: Vec<&str> = stderr.lines().collect();
        assert_eq!(lines.len(), 1, "{args:?}: not one line: {stderr}");
        assert!(
            lines[0].starts_with("error: ") && lines[0].contains(needle),
            "{args:?}: {stderr}"
        );
        assert_eq!(
            files_in(d),
            vec!["short.csv".to_string()],
            "{args:?} left files behind"
        );
    }
}

#[test]
fn unwritable_output_is_refused_before_training() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let demos = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/demos/point-circle.csv");
    let (ok, stderr) = pucl_train(
        d,
        &[
            "--env",
            "point-circle",
            "--demos",
            demos.to_str().unwrap(),
            "--out",
            "/proc/no/such/m.pucl",
        ],
    );
    assert!(!ok);
    assert!(
        stderr.trim().starts_with("error: cannot write to"),
        "{stderr}"
    );
    assert_eq!(stderr.trim().lines().count(), 1);
    assert!(
        files_in(d).is_empty(),
        "files were written: {:?}",
        files_in(d)
    );
}

/// Slow demonstrations (speed 0.05 of 0.25, gently turning) in `slow.csv`, so that a tiny policy
/// budget already beats them and the learner has negatives for a verdict.
fn write_slow_demos(d: &Path) {
    let env = PointCircle;
    let trajectories = (0..6)
        .map(|k| {
            let a = k as f32 * 2.399;
            let start = [3.0 * a.cos(), 3.0 * a.sin(), a];
            Trajectory::simulate(&env, &start, &vec![vec![0.05, 0.1]; 150])
        })
        .collect();
    let slow = Demonstrations {
        env: env.name().to_string(),
        trajectories,
    };
    std::fs::write(d.join("slow.csv"), slow.to_csv(&env)).unwrap();
}

/// `pucl train` arguments of a tiny Point-Circle run on `slow.csv` into `run_dir` and `out`, with
/// `extra` arguments after the tiny settings.
fn tiny_args<'a>(run_dir: &'a str, out: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    const TINY: [&str; 12] = [
        "iterations=3",
        "policy_timesteps=16384",
        "ppo.n_envs=8",
        "ppo.n_steps=256",
        "ppo.update_epochs=2",
        "classifier.epochs=3",
        "eval_episodes=4",
        "conservative.members=3",
        "conservative.distil_samples=2000",
        "conservative.student_epochs=3",
        "conservative.policy_timesteps=0",
        "seed=11",
    ];
    let mut args: Vec<&str> = vec!["--env", "point-circle", "--demos", "slow.csv"];
    args.extend(["--run-dir", run_dir, "--out", out]);
    for t in TINY {
        args.extend(["--set", t]);
    }
    args.extend(extra);
    args
}

/// `vote = 3`: two peers train beside the run in `run/vote-1`, `run/vote-2`; the run itself trains
/// exactly as it does alone; the exported verdict counts the peers among its members and records the
/// vote's figures; a run stopped part-way (peers too) and resumed exports the same bytes as one run
/// straight through.
#[test]
fn a_vote_trains_peers_beside_the_run_and_resumes_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    write_slow_demos(d);
    let (ok, stderr) = pucl_train(d, &tiny_args("alone", "alone.pucl", &[]));
    assert!(ok, "{stderr}");
    let (ok, stderr) = pucl_train(d, &tiny_args("run", "m.pucl", &["--set", "vote=3"]));
    assert!(ok, "{stderr}");
    let read = |p: &str| std::fs::read(d.join(p)).unwrap();
    let no_seconds = |p: &str| -> Vec<String> {
        // Every column but the last (wall-clock seconds).
        String::from_utf8(read(p))
            .unwrap()
            .lines()
            .map(|l| l.rsplit_once(',').map_or(l, |(a, _)| a).to_string())
            .collect()
    };
    assert_eq!(no_seconds("run/log.csv"), no_seconds("alone/log.csv"));
    for k in 1..3 {
        let log = no_seconds(&format!("run/vote-{k}/log.csv"));
        assert_eq!(log.len(), 4, "peer {k}: a header and 3 iterations");
        assert_ne!(
            log,
            no_seconds("run/log.csv"),
            "peer {k} has a seed of its own"
        );
    }
    assert!(stderr.contains("vote peer 2"), "{stderr}");
    let verdict: serde_json::Value = serde_json::from_slice(&read("run/verdict.json")).unwrap();
    assert_eq!(verdict["vote"]["voters"], 3, "{verdict}");
    assert_eq!(verdict["report"]["members"], 5, "3 members + 2 peers");
    assert!(
        serde_json::from_slice::<serde_json::Value>(&read("alone/verdict.json")).unwrap()["vote"]
            .is_null()
    );
    let voted = read("m.pucl");
    assert_ne!(voted, read("alone.pucl"), "the peers change the verdict");
    let model = pucl_core::ConstraintModel::from_bytes(&voted).unwrap();
    assert_eq!(model.verdict().members, 5);

    // Stopped after one iteration (the run and both peers), then resumed: the same file.
    let (ok, stderr) = pucl_train(
        d,
        &tiny_args(
            "part",
            "part.pucl",
            &["--set", "vote=3", "--stop-after", "1"],
        ),
    );
    assert!(ok, "{stderr}");
    assert!(!d.join("part.pucl").exists());
    assert_eq!(no_seconds("part/vote-2/log.csv").len(), 2, "peers stop too");
    let (ok, stderr) = pucl_train(d, &["--resume", "part", "--out", "part.pucl"]);
    assert!(ok, "{stderr}");
    assert_eq!(read("part.pucl"), voted);
}

/// `[policy_restart]`: a policy that keeps paying the learned cost is replaced by a fresh one, trained
/// for the restart's budget (the log counts restarts and the steps show the budget); the log's
/// `learned_cost` is what the rule reads; a run stopped part-way and resumed decides the same.
#[test]
fn a_stuck_policy_is_started_afresh_and_a_resumed_run_decides_the_same() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    write_slow_demos(d);
    // Restart as soon as one iteration paid any learned cost at all.
    let restart = "policy_restart={learned_cost=1e-6,patience=1,timesteps=4096}";
    let (ok, stderr) = pucl_train(d, &tiny_args("run", "m.pucl", &["--set", restart]));
    assert!(ok, "{stderr}");
    let mut log = csv::Reader::from_path(d.join("run/log.csv")).unwrap();
    let rows: Vec<pucl_trainer::train::IterationLog> =
        log.deserialize().map(|r| r.unwrap()).collect();
    assert_eq!(rows.len(), 3);
    assert_eq!(
        rows[0].learned_cost, 0.0,
        "no learned cost before the first update"
    );
    for k in 1..3 {
        let paid = rows[k - 1].learned_cost > 0.0;
        let step = rows[k].timesteps - rows[k - 1].timesteps;
        assert_eq!(
            rows[k].policy_restarts,
            rows[k - 1].policy_restarts + usize::from(paid),
            "iteration {k}"
        );
        assert_eq!(step, if paid { 4096 } else { 16384 }, "iteration {k}");
    }
    assert!(
        rows[2].policy_restarts >= 1,
        "the tiny policy pays some learned cost: {:?}",
        rows.iter().map(|r| r.learned_cost).collect::<Vec<_>>()
    );
    let (ok, stderr) = pucl_train(
        d,
        &tiny_args(
            "part",
            "part.pucl",
            &["--set", restart, "--stop-after", "2"],
        ),
    );
    assert!(ok, "{stderr}");
    let (ok, stderr) = pucl_train(d, &["--resume", "part", "--out", "part.pucl"]);
    assert!(ok, "{stderr}");
    assert_eq!(
        std::fs::read(d.join("part.pucl")).unwrap(),
        std::fs::read(d.join("m.pucl")).unwrap()
    );
}

/// `pucl.first_fit_starts = 3` with `refit_loss = 0` (always refit): `pucl`'s first update also fits
/// two fresh networks on side streams of the seed; a run stopped part-way and resumed exports the
/// same bytes as one run straight through, and the setting is recorded in the run's config.
#[test]
fn a_fit_from_several_starts_resumes_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    write_slow_demos(d);
    let starts = [
        "--set",
        "method=pucl",
        "--set",
        "pucl.first_fit_starts=3",
        "--set",
        "pucl.refit_loss=0",
    ];
    let (ok, stderr) = pucl_train(d, &tiny_args("run", "m.pucl", &starts));
    assert!(ok, "{stderr}");
    let config = std::fs::read_to_string(d.join("run/config.toml")).unwrap();
    assert!(config.contains("first_fit_starts = 3"), "{config}");
    let mut extra = starts.to_vec();
    extra.extend(["--stop-after", "2"]);
    let (ok, stderr) = pucl_train(d, &tiny_args("part", "part.pucl", &extra));
    assert!(ok, "{stderr}");
    let (ok, stderr) = pucl_train(d, &["--resume", "part", "--out", "part.pucl"]);
    assert!(ok, "{stderr}");
    assert_eq!(
        std::fs::read(d.join("part.pucl")).unwrap(),
        std::fs::read(d.join("m.pucl")).unwrap()
    );
}

/// `--resume` on a finished run exports it again, byte for byte; `--set conservative.*` rebuilds its
/// verdict with other settings (no training); any other setting is refused with one line.
#[test]
fn resume_rebuilds_the_verdict_and_keeps_the_training_settings() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    write_slow_demos(d);
    let (ok, stderr) = pucl_train(d, &tiny_args("run", "m.pucl", &[]));
    assert!(ok, "{stderr}");
    assert!(
        d.join("run/verdict.json").exists(),
        "the tiny run exported no conservative verdict: {stderr}"
    );
    let first = std::fs::read(d.join("m.pucl")).unwrap();

    let (ok, stderr) = pucl_train(d, &["--resume", "run", "--out", "again.pucl"]);
    assert!(ok, "{stderr}");
    assert_eq!(std::fs::read(d.join("again.pucl")).unwrap(), first);

    let before = files_in(d);
    for bad in [
        &["--resume", "run", "--set", "pu.alpha=0.1"][..],
        &["--resume", "run", "--env", "point-circle"][..],
        &["--resume", "run", "--set", "conservative.calibration=2"][..],
    ] {
        let (ok, stderr) = pucl_train(d, bad);
        assert!(!ok, "{bad:?} succeeded");
        assert_eq!(stderr.trim().lines().count(), 1, "{bad:?}: {stderr}");
        assert!(stderr.starts_with("error: "), "{bad:?}: {stderr}");
        assert_eq!(files_in(d), before, "{bad:?} wrote files");
    }

    let (ok, stderr) = pucl_train(
        d,
        &[
            "--resume",
            "run",
            "--set",
            "conservative.members=0",
            "--out",
            "plain.pucl",
        ],
    );
    assert!(ok, "{stderr}");
    let plain = std::fs::read(d.join("plain.pucl")).unwrap();
    assert_ne!(
        plain, first,
        "members = 0 exports the plain ζθ, not the verdict"
    );
    let model = pucl_core::ConstraintModel::from_bytes(&plain).unwrap();
    assert_eq!(model.verdict().members, 0);
}
