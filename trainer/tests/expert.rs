//! Experts: the same seed gives the same demonstrations; the CLI reports bad input in one line.

use pucl_trainer::demos::Demonstrations;
use pucl_trainer::env::{Environment, PointCircle, Variant};
use pucl_trainer::expert::{self, ExpertConfig};
use pucl_trainer::PpoConfig;
use std::process::Command;

fn tiny_config(members: usize) -> ExpertConfig {
    ExpertConfig {
        env: "point-circle".into(),
        variant: Variant::Code,
        ppo: PpoConfig {
            n_envs: 4,
            n_steps: 64,
            update_epochs: 2,
            ..PpoConfig::default()
        },
        timesteps: 512,
        demos: 3,
        demo_len: 20,
        deterministic: true,
        max_starts: 30,
        members,
        min_mean_return: None,
    }
}

fn tiny(seed: u64) -> Demonstrations {
    expert::run(&PointCircle, &tiny_config(1), seed).demos
}

#[test]
fn the_best_of_several_members_records_the_demonstrations() {
    let one = expert::run(&PointCircle, &tiny_config(1), 5);
    let three = expert::run(&PointCircle, &tiny_config(3), 5);
    // Member 0 of the three is the single expert, recorded from the same starts.
    assert_eq!(one.member, 0);
    assert!(three.demos.trajectories.len() >= one.demos.trajectories.len());
    if three.demos.trajectories.len() == one.demos.trajectories.len() {
        assert!(three.demos.mean_return() >= one.demos.mean_return());
    }
    if three.member == 0 {
        assert!(three.demos == one.demos);
    }
    let starts = |d: &Demonstrations| {
        d.trajectories
            .iter()
            .map(|t| t.start().to_vec())
            .collect::<Vec<_>>()
    };
    assert_eq!(
        starts(&three.demos)[0],
        starts(&one.demos)[0],
        "same start states for every member"
    );
}

#[test]
fn same_seed_gives_identical_demonstrations() {
    let (a, b) = std::thread::scope(|s| {
        let a = s.spawn(|| tiny(5));
        let b = s.spawn(|| tiny(5));
        (a.join().unwrap(), b.join().unwrap())
    });
    assert_eq!(a.trajectories.len(), 3);
    assert!(a == b);
    assert_eq!(a.to_csv(&PointCircle), b.to_csv(&PointCircle));
    assert!(tiny(6) != a);
    // Every recorded trajectory is free of true violations and 20 steps long.
    for t in &a.trajectories {
        assert_eq!((t.len(), t.true_violations(&PointCircle)), (20, Some(0)));
    }
    let q = expert::quality(&PointCircle, &a);
    assert_eq!((q.count, q.violations), (3, 0));
}

#[test]
fn acceptance_criteria() {
    let env = PointCircle;
    let good = expert::DemoQuality {
        count: 20,
        mean_return: 13.0,
        min_return: 11.0,
        violations: 0,
        max_goal_distance: None,
        boundary_coverage: None,
    };
    assert!(expert::check_acceptance(&env, &good, 20, None).is_ok());
    let low = expert::DemoQuality {
        mean_return: 11.9,
        ..good.clone()
    };
    assert_eq!(
        expert::check_acceptance(&env, &low, 20, None),
        Err(expert::BelowAcceptance::LowReturn {
            mean: 11.9,
            floor: 12.0
        })
    );
    assert!(
        expert::check_acceptance(&env, &low, 20, Some(11.0)).is_ok(),
        "a lower floor from the config accepts it"
    );
    let bad = expert::DemoQuality {
        violations: 2,
        ..good.clone()
    };
    assert!(expert::check_acceptance(&env, &bad, 20, None).is_err());
    let obstacle = pucl_trainer::env::PointObstacle::default();
    let far = expert::DemoQuality {
        max_goal_distance: Some(0.5),
        ..good
    };
    let err = expert::check_acceptance(&obstacle, &far, 20, None).unwrap_err();
    assert_eq!(err, expert::BelowAcceptance::MissesGoal(0.5));
    assert!(err.to_string().contains("goal"), "{err}");
}

/// The built-in expert files hold exactly the settings that recorded the committed demonstrations
/// (before they moved to `trainer/configs/experts/`, these were `ExpertConfig::for_env`).
#[test]
fn builtin_expert_configs_are_the_ones_that_recorded_the_committed_demonstrations() {
    let pc = ExpertConfig::builtin("point-circle", &[]).unwrap();
    let expected = ExpertConfig {
        env: "point-circle".into(),
        variant: Variant::Code,
        ppo: PpoConfig::default(),
        timesteps: 1_000_000,
        demos: 20,
        demo_len: 150,
        deterministic: true,
        max_starts: 200,
        members: 3,
        min_mean_return: None,
    };
    assert_eq!(pc, expected);
    let po = ExpertConfig::builtin("point-obstacle", &[]).unwrap();
    let ppo = PpoConfig {
        penalty_weight: 5.0,
        ..PpoConfig::default()
    };
    let expected = ExpertConfig {
        env: "point-obstacle".into(),
        ppo,
        timesteps: 2_000_000,
        demos: 6,
        demo_len: 175,
        max_starts: 60,
        members: 1,
        ..expected
    };
    assert_eq!(po, expected);
    let ant = ExpertConfig::builtin("ant-wall", &["timesteps=7".into()]).unwrap();
    let train = pucl_trainer::config::TrainConfig::builtin("ant-wall").unwrap();
    assert_eq!(ant.timesteps, 7);
    assert_eq!(
        ant.ppo,
        PpoConfig {
            penalty_weight: 5.0,
            target_kl: Some(0.03),
            ..train.ppo
        }
    );
    assert_eq!((ant.demos, ant.demo_len, ant.max_starts), (45, 500, 450));
    assert!(ExpertConfig::builtin("point-circle", &["demos=0".into()]).is_err());
    assert!(ExpertConfig::builtin("point-square", &[]).is_err());
}

/// `--out` into a folder that does not exist yet: the folder is made before the training (which a
/// missing folder used to waste: the error came only when the demonstrations were written).
#[test]
fn cli_expert_makes_the_output_folder() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("new/folder/demos.csv");
    let tiny = [
        "timesteps=512",
        "demos=2",
        "demo_len=10",
        "members=1",
        "ppo.n_envs=4",
        "ppo.n_steps=64",
    ];
    let mut args = vec!["expert", "--env", "point-circle"];
    for t in &tiny {
        args.extend(["--set", t]);
    }
    let out_text = out.display().to_string();
    args.extend(["--out", &out_text]);
    // A 512-step expert is below Point-Circle's acceptance (the exit says so), but it writes its
    // demonstrations first.
    let (_, stderr) = pucl(&args);
    assert!(out.exists(), "{stderr}");
    assert!(out.with_extension("summary.csv").exists(), "{stderr}");
    let blocked = dir.path().join("file");
    std::fs::write(&blocked, "").unwrap();
    let under_file = blocked.join("demos.csv").display().to_string();
    let (ok, stderr) = pucl(&["expert", "--env", "point-circle", "--out", &under_file]);
    assert!(!ok && stderr.contains("cannot create"), "{stderr}");
    assert!(
        !stderr.contains("training"),
        "fails before training: {stderr}"
    );
}

fn pucl(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_pucl"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn cli_bad_input_is_a_one_line_error_and_a_failing_exit() {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p.display().to_string()
    };
    let header = "traj,t,x,y,psi,speed,omega\n";
    let malformed = write("malformed.csv", &format!("{header}0,0,1,2,oops,0.25,0\n"));
    let columns = write("columns.csv", &format!("{header}0,0,1,2,3,0.25\n"));
    let good = write(
        "good.csv",
        &format!("{header}0,0,1,2,3,0.25,0\n0,1,1,2,3,0.25,0\n"),
    );
    let missing = dir.path().join("missing.csv").display().to_string();
    let cases: [(&[&str], &str); 5] = [
        (
            &["expert", "--env", "point-square"],
            "unknown environment 'point-square'",
        ),
        (
            &["demos", "--env", "nope", &good],
            "unknown environment 'nope'",
        ),
        (
            &["demos", "--env", "point-circle", &missing],
            "cannot read demonstrations",
        ),
        (
            &["demos", "--env", "point-circle", &malformed],
            "line 2: malformed number 'oops' in column 'psi'",
        ),
        (
            &["demos", "--env", "point-circle", &columns],
            "line 2: wrong column count: expected 7, found 6",
        ),
    ];
    for (args, message) in cases {
        let (ok, stderr) = pucl(args);
        assert!(!ok, "{args:?} succeeded");
        assert_eq!(stderr.lines().count(), 1, "{args:?}: {stderr}");
        assert!(
            stderr.starts_with("error: ") && stderr.contains(message),
            "{args:?}: {stderr}"
        );
    }
    let (ok, stderr) = pucl(&["demos", "--env", "point-circle", &good]);
    assert!(ok, "{stderr}");
}

#[test]
fn cli_expert_writes_loadable_demonstrations_and_a_summary() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("pc.csv");
    let (_, stderr) = pucl(&[
        "expert",
        "--env",
        "point-circle",
        "--set",
        "timesteps=2048",
        "--set",
        "demos=2",
        "--out",
        out.to_str().unwrap(),
    ]);
    // So small a budget may or may not meet the acceptance bar; the files are written either way.
    assert!(stderr.contains("training point-circle expert"), "{stderr}");
    let demos = Demonstrations::read(&out, &PointCircle).unwrap();
    assert_eq!(demos.trajectories.len(), 2);
    assert!(demos
        .trajectories
        .iter()
        .all(|t| t.len() == 150 && t.true_violations(&PointCircle) == Some(0)));
    let summary = std::fs::read_to_string(dir.path().join("pc.summary.csv")).unwrap();
    assert_eq!(summary.lines().count(), 3);
    assert_eq!(PointCircle.name(), "point-circle");
}
