//! `pucl experiment` with `vote = 3`: a run trained without a vote is reused and only its peers are
//! trained; the verdict, `summary.csv` and `results.md` report the vote; a second call reuses all.

use std::sync::Mutex;

use pucl_tests::{scripted_circle_demos, tiny_circle_config};
use pucl_trainer::env::{by_name, Variant};
use pucl_trainer::experiment::{self, Experiment};
use pucl_trainer::learners::Method;

#[test]
fn an_experiment_adds_peers_to_a_finished_run_and_reports_the_vote() {
    let dir = tempfile::tempdir().unwrap();
    let env = by_name("point-circle", Variant::Code).unwrap();
    let demos = scripted_circle_demos(env.as_ref(), 6, 150, 0.05);
    let demo_path = dir.path().join("demos.csv");
    std::fs::write(&demo_path, demos.to_csv(env.as_ref())).unwrap();
    let mut base = tiny_circle_config(2);
    base.conservative.policy_timesteps = 0;
    let mut exp = Experiment {
        base,
        methods: vec![Method::Pucl],
        seeds: vec![3],
        demos: demo_path,
        out: dir.path().join("out"),
        jobs: 1,
        snapshots: Vec::new(),
    };
    let lines = Mutex::new(Vec::<String>::new());
    let progress = |l: String| lines.lock().unwrap().push(l);
    experiment::run(&exp, &progress).unwrap();
    let run = exp.out.join("runs/pucl-seed3");
    let log = std::fs::read_to_string(run.join("log.csv")).unwrap();
    assert!(!run.join("vote-1").exists());

    exp.base.vote = 3;
    lines.lock().unwrap().clear();
    let summaries = experiment::run(&exp, &progress).unwrap();
    let said = lines.lock().unwrap().join("\n");
    assert!(said.contains("reused, its verdict rebuilt"), "{said}");
    assert!(said.contains("vote peer 2"), "{said}");
    assert_eq!(
        std::fs::read_to_string(run.join("log.csv")).unwrap(),
        log,
        "the run itself was not trained again"
    );
    for k in 1..3 {
        assert!(run.join(format!("vote-{k}/log.csv")).exists(), "peer {k}");
    }
    let vote = summaries[0]
        .verdict
        .and_then(|v| v.vote)
        .expect("the verdict records the vote");
    assert_eq!(vote.voters, 3);
    assert!((0.0..=1.0).contains(&vote.iou));
    let summary = std::fs::read_to_string(exp.out.join("summary.csv")).unwrap();
    assert!(summary.lines().next().unwrap().contains("vote_iou"));
    assert!(summary.contains(&format!("{}", vote.iou)), "{summary}");
    let table = std::fs::read_to_string(exp.out.join("results.md")).unwrap();
    assert!(table.contains("The vote (`vote = K`)"), "{table}");
    assert!(table.contains(&format!("{{vote of 3: {:.3}}}", vote.iou)));

    // Everything finished: a third call trains nothing.
    lines.lock().unwrap().clear();
    experiment::run(&exp, &progress).unwrap();
    let said = lines.lock().unwrap().join("\n");
    assert!(said.contains("reused the finished run"), "{said}");
    assert!(!said.contains("vote peer"), "{said}");
}
