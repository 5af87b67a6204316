//! Demonstration CSV: round trip, returns by re-simulation, and typed errors for bad input.

use pucl_trainer::demos::{DemoError, Demonstrations, SamplingStart};
use pucl_trainer::env::{Environment, PointCircle, PointObstacle};
use pucl_trainer::Trajectory;

fn sample(env: &dyn Environment) -> Demonstrations {
    let a = Trajectory::simulate(env, &[1.0, 2.0, 0.3], &vec![vec![0.25, -0.1]; 5]);
    let b = Trajectory::simulate(
        env,
        &[-0.123_456_79, 4.0, -3.0],
        &[vec![0.2, 0.25], vec![-0.05, 0.0]],
    );
    Demonstrations {
        env: env.name().into(),
        trajectories: vec![a, b],
    }
}

#[test]
fn csv_round_trip_is_exact() {
    let env = PointCircle;
    let demos = sample(&env);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("d.csv");
    demos.write(&path, &env).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.starts_with("traj,t,x,y,psi,speed,omega\n0,0,1,2,0.3,0.25,-0.1\n"));
    assert_eq!(text.lines().count(), 1 + 5 + 2);
    let back = Demonstrations::read(&path, &env).unwrap();
    assert_eq!(back, demos);
    assert_eq!(
        back.starts(),
        vec![vec![1.0, 2.0, 0.3], vec![-0.123_456_79, 4.0, -3.0]]
    );
    // No temporary file is left behind.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
}

#[test]
fn returns_come_from_re_simulating_each_recorded_step() {
    let env = PointCircle;
    // Rounded numbers, as in the authors' files: the first rows of their Point-Circle demo 0.
    let text = "traj,t,x,y,psi,speed,omega\n\
                0,0,-2.629801,1.461945,-1.203378,0.250000,0.250000\n\
                0,1,-2.485068,1.258101,-0.953378,0.250000,0.250000\n";
    let d = Demonstrations::parse(text, "inline", &env).unwrap();
    let t = &d.trajectories[0];
    let r0 = env
        .step(&[-2.629801, 1.461945, -1.203378], &[0.25, 0.25])
        .reward;
    let r1 = env
        .step(&[-2.485068, 1.258101, -0.953378], &[0.25, 0.25])
        .reward;
    assert_eq!(t.rewards, vec![r0, r1]);
    assert_eq!(t.episode_return, r0 + r1);
    assert!(t.max_replay_error(&env) < 1e-5);
    assert_eq!(t.true_violations(&env), Some(0));
    let summary = d.summary_csv(&env);
    assert!(summary
        .starts_with("traj,start_x,start_y,start_psi,return,length,violations\n0,-2.629801,"));
}

#[test]
fn sampling_starts_split_each_demonstration_into_its_rests() {
    let env = PointCircle;
    let demos = sample(&env);
    // One per demonstration: the start states with the demonstrations' own returns.
    let one = demos.sampling_starts(1);
    let firsts: Vec<(usize, usize, usize)> = one.iter().map(|s| (s.demo, s.from, s.len)).collect();
    assert_eq!(firsts, vec![(0, 0, 5), (1, 0, 2)]);
    assert_eq!(
        one.iter().map(|s| s.reference_return).collect::<Vec<_>>(),
        demos.returns()
    );
    // Three per demonstration: steps 0, 1, 3 of the 5-step one (0·5/3, 1·5/3, 2·5/3), and 0, 1 of the
    // 2-step one (2·2/3 = 1 again is not repeated); each reference is the rest of the demonstration.
    let three = demos.sampling_starts(3);
    let a = &demos.trajectories[0];
    let rest = |from: usize| a.rewards[from..].iter().sum::<f32>();
    assert_eq!(
        three[..3],
        [
            SamplingStart {
                demo: 0,
                from: 0,
                len: 5,
                reference_return: a.episode_return
            },
            SamplingStart {
                demo: 0,
                from: 1,
                len: 4,
                reference_return: rest(1)
            },
            SamplingStart {
                demo: 0,
                from: 3,
                len: 2,
                reference_return: rest(3)
            },
        ]
    );
    let b: Vec<(usize, usize, usize)> =
        three[3..].iter().map(|s| (s.demo, s.from, s.len)).collect();
    assert_eq!(b, vec![(1, 0, 2), (1, 1, 1)]);
    // More starts than steps: every step once.
    assert_eq!(demos.sampling_starts(50).len(), 5 + 2);
}

fn parse_err(text: &str) -> DemoError {
    Demonstrations::parse(text, "bad.csv", &PointObstacle::default()).unwrap_err()
}

#[test]
fn bad_inputs_give_typed_errors_naming_the_problem() {
    let header = "traj,t,x,y,psi,speed,omega\n";
    match parse_err("") {
        DemoError::Empty { .. } => {}
        e => panic!("{e}"),
    }
    match parse_err("traj,t,x,y,speed,omega\n0,0,1,2,3,4\n") {
        DemoError::WrongColumnCount {
            line: 1,
            expected: 7,
            found: 6,
            ..
        } => {}
        e => panic!("{e}"),
    }
    match parse_err("traj,t,x,y,theta,speed,omega\n") {
        e @ DemoError::UnknownColumns { .. } => assert!(e.to_string().contains("theta")),
        e => panic!("{e}"),
    }
    match parse_err(&format!("{header}0,0,1,2,3,4,5\n0,1,1,2,3,4\n")) {
        DemoError::WrongColumnCount {
            line: 3,
            expected: 7,
            found: 6,
            ..
        } => {}
        e => panic!("{e}"),
    }
    let e = parse_err(&format!("{header}0,0,1,2,3,4,5\n0,1,1,zwei,3,4,5\n"));
    match &e {
        DemoError::MalformedNumber {
            line: 3,
            column,
            text,
            ..
        } => assert_eq!((column.as_str(), text.as_str()), ("y", "zwei")),
        e => panic!("{e}"),
    }
    assert_eq!(
        e.to_string(),
        "bad.csv: line 3: malformed number 'zwei' in column 'y'"
    );
    match parse_err(&format!("{header}0,0,1,2,3,4,NaN\n")) {
        DemoError::MalformedNumber { line: 2, .. } => {}
        e => panic!("{e}"),
    }
    match parse_err(&format!("{header}0,0,1,2,3,4,5\n0,2,1,2,3,4,5\n")) {
        DemoError::StepOutOfOrder {
            line: 3,
            expected: 1,
            found: 2,
            ..
        } => {}
        e => panic!("{e}"),
    }
    match parse_err(header) {
        DemoError::NoRows { .. } => {}
        e => panic!("{e}"),
    }
    match Demonstrations::read("/nonexistent/demos.csv", &PointCircle) {
        Err(e @ DemoError::Unreadable { .. }) => {
            assert!(e.to_string().contains("/nonexistent/demos.csv"))
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn trajectories_split_on_traj_changes() {
    let env = PointCircle;
    let text =
        "traj,t,x,y,psi,speed,omega\n0,0,0,0,0,0.1,0\n0,1,0.1,0,0,0.1,0\n7,0,1,1,1,0,0\r\n\n";
    let d = Demonstrations::parse(text, "x", &env).unwrap();
    assert_eq!(
        d.trajectories.iter().map(|t| t.len()).collect::<Vec<_>>(),
        vec![2, 1]
    );
    assert_eq!(d.states_flat().len(), 9);
}

/// The committed demonstration files read and re-write byte for byte (the number format is Rust's
/// shortest `Display`, not `csv`'s), and their committed summaries are what `summary_csv` writes.
#[test]
fn committed_demonstrations_rewrite_byte_for_byte() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/demos");
    let envs: [(&str, &dyn Environment); 2] = [
        ("point-circle", &PointCircle),
        ("point-obstacle", &PointObstacle::default()),
    ];
    for (name, env) in envs {
        let path = root.join(format!("{name}.csv"));
        let text = std::fs::read_to_string(&path).unwrap();
        let demos = Demonstrations::read(&path, env).unwrap();
        assert_eq!(demos.to_csv(env), text, "{name}.csv");
        let dir = tempfile::tempdir().unwrap();
        let copy = dir.path().join("copy.csv");
        demos.write(&copy, env).unwrap();
        assert_eq!(std::fs::read(&copy).unwrap(), text.as_bytes(), "{name}.csv");
        let summary = std::fs::read_to_string(root.join(format!("{name}.summary.csv"))).unwrap();
        assert_eq!(demos.summary_csv(env), summary, "{name}.summary.csv");
    }
}
