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
    let cases: [(&[&str], &str); 6] = [
        (&["--env", "point-nowhere"], "point-nowhere"),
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

/// `--resume` on a finished run exports it again, byte for byte; `--set conservative.*` rebuilds its
/// verdict with other settings (no training); any other setting is refused with one line.
#[test]
fn resume_rebuilds_the_verdict_and_keeps_the_training_settings() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // Slow demonstrations (speed 0.05 of 0.25, gently turning), so that a tiny policy budget already
    // beats them and the learner has negatives for a verdict.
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
    let tiny = [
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
    args.extend(["--run-dir", "run", "--out", "m.pucl"]);
    for t in &tiny {
        args.extend(["--set", t]);
    }
    let (ok, stderr) = pucl_train(d, &args);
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
