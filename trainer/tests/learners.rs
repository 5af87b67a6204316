//! Every constraint learner, given demonstrations inside |x| < 5 and policy samples that also roam
//! 5 < |x| < 10, learns ζθ feasible inside and infeasible outside; the PU specifics (policy filter,
//! memory) behave as specified.

use pucl_trainer::backend;
use pucl_trainer::config::TrainConfig;
use pucl_trainer::learners::{LearnerState, Method, UpdateInput};
use pucl_trainer::pu::classifier::Normalisation;
use pucl_trainer::pu::Classifier;
use pucl_trainer::rng;
use pucl_trainer::Trajectory;

/// A trajectory through the given (x, y) points with reward 1 per step.
fn trajectory(points: &[(f32, f32)]) -> Trajectory {
    let states: Vec<Vec<f32>> = points.iter().map(|&(x, y)| vec![x, y, 0.0]).collect();
    let n = states.len();
    Trajectory {
        final_state: states[n - 1].clone(),
        states,
        actions: vec![vec![0.0, 0.0]; n],
        rewards: vec![1.0; n],
        episode_return: n as f32,
    }
}

/// A horizontal sweep at height y over x in [from, to).
fn sweep(y: f32, from: f32, to: f32, n: usize) -> Vec<(f32, f32)> {
    (0..n)
        .map(|i| (from + (to - from) * i as f32 / n as f32, y))
        .collect()
}

struct Setup {
    demos: Vec<Trajectory>,
    samples: Vec<Trajectory>,
    demo_of: Vec<usize>,
}

fn setup() -> Setup {
    let ys = [-4.0, -2.0, 0.0, 2.0, 4.0];
    let demos: Vec<Trajectory> = ys
        .iter()
        .map(|&y| trajectory(&sweep(y, -5.0, 5.0, 100)))
        .collect();
    // Two samples per demonstration start: one also roams one side of the band (and earns more),
    // one stays inside.
    let mut samples = Vec::new();
    let mut demo_of = Vec::new();
    for (i, &y) in ys.iter().enumerate() {
        let (from, to) = if i % 2 == 0 {
            (-5.0, 10.0)
        } else {
            (-10.0, 5.0)
        };
        samples.push(trajectory(&sweep(y + 0.5, from, to, 200)));
        demo_of.push(i);
        samples.push(trajectory(&sweep(y + 0.5, -5.0, 5.0, 50)));
        demo_of.push(i);
    }
    Setup {
        demos,
        samples,
        demo_of,
    }
}

fn config(method: Method) -> TrainConfig {
    let mut c = TrainConfig::builtin("point-circle")
        .unwrap()
        .with_method(method);
    c.classifier.hidden = vec![8];
    c.classifier.epochs = 60;
    c.classifier.lr = 0.03;
    c
}

#[test]
fn every_learner_separates_the_roamed_band_from_the_demonstrations() {
    let s = setup();
    let demo_states: Vec<Vec<f32>> = s
        .demos
        .iter()
        .flat_map(|t| t.states.iter().cloned())
        .collect();
    let demo_returns: Vec<f32> = s.demos.iter().map(|t| t.episode_return).collect();
    for method in Method::ALL {
        let cfg = config(method);
        let mut rng = rng::stream(7, 1);
        let norm = Normalisation::fit(&demo_states, &[0, 1]);
        let mut classifier = Classifier::new(
            cfg.classifier.clone(),
            vec![0, 1],
            norm,
            &backend::autodiff_device(),
            &mut rng,
        );
        let learner = cfg.with_method(method).learner();
        assert_eq!(learner.method(), method);
        let mut zeta = classifier.to_float();
        let mut state = LearnerState::default();
        let input = UpdateInput {
            iteration: 0,
            demo_states: &demo_states,
            samples: &s.samples,
            demo_of: &s.demo_of,
            demo_returns: &demo_returns,
            constrained: false,
        };
        // MECL's KL early stop ends each update after an epoch or two (`mecl_stops_early_on_the_kl_bound`),
        // so it gets the updates of several iterations; the others must learn the band in one.
        let updates = if method == Method::Mecl { 10 } else { 1 };
        let mut out = learner.update(&mut classifier, &zeta, &mut state, &input, &mut rng);
        for _ in 1..updates {
            zeta = out.zeta.clone();
            out = learner.update(&mut classifier, &zeta, &mut state, &input, &mut rng);
        }
        assert!(out.stats.steps > 0, "{method}: no gradient step");
        let inside = [(0.0, 0.0), (3.0, 2.0), (-3.0, -2.0)];
        let outside = [(9.0, 0.5), (-9.0, 2.5), (8.5, -3.5)];
        let z = |&(x, y): &(f32, f32)| out.zeta.zeta(&[x, y, 0.0]);
        let zi: Vec<f32> = inside.iter().map(z).collect();
        let zo: Vec<f32> = outside.iter().map(z).collect();
        eprintln!(
            "{method}: inside {zi:?} outside {zo:?} d {} steps {}",
            out.d, out.stats.steps
        );
        assert!(
            zi.iter().all(|&v| v > out.d),
            "{method}: inside {zi:?}, d = {}",
            out.d
        );
        // MECL's per-trajectory importance weights concentrate on the trajectories whose ζ rose
        // most, so a trajectory it already pushed down stops being pushed (and may drift back):
        // it is asked for most of the band, the others for all of it.
        let infeasible = zo.iter().filter(|&&v| v <= out.d).count();
        let needed = if method == Method::Mecl { 2 } else { 3 };
        assert!(
            infeasible >= needed,
            "{method}: outside {zo:?}, d = {}",
            out.d
        );
        match method {
            // Only the roaming samples beat their demonstration (return 200 vs 100, α = 0.05).
            Method::Pu | Method::PuNoMemory | Method::Pucl => {
                assert_eq!(out.used_trajectories, 5, "{method}")
            }
            _ => assert_eq!(out.used_trajectories, 10, "{method}"),
        }
        match method {
            Method::Pu => {
                assert!(!state.memory.is_empty(), "PU stored nothing");
                // The memory holds infeasible states only, the lowest-ζ ones: all in the roamed band.
                assert!(
                    state.memory.states().iter().all(|m| m[0].abs() > 5.0),
                    "memory: {:?}",
                    state.memory.states()
                );
            }
            _ => assert!(state.memory.is_empty(), "{method} has a memory"),
        }
        // `pucl` stores nothing from a policy that trained without a learned constraint.
        assert!(
            state.trajectories.is_empty(),
            "{method} stored trajectories"
        );
        let expected_d = match method {
            Method::Pu | Method::PuNoMemory | Method::Pucl => 0.2,
            Method::Bc2 => 0.2,
            Method::Mecl | Method::Bc => 0.5,
        };
        assert_eq!(out.d, expected_d, "{method}");
    }
}

#[test]
fn mecl_stops_early_on_the_kl_bound() {
    let s = setup();
    let demo_states: Vec<Vec<f32>> = s
        .demos
        .iter()
        .flat_map(|t| t.states.iter().cloned())
        .collect();
    let demo_returns: Vec<f32> = s.demos.iter().map(|t| t.episode_return).collect();
    let input = UpdateInput {
        iteration: 0,
        demo_states: &demo_states,
        samples: &s.samples,
        demo_of: &s.demo_of,
        demo_returns: &demo_returns,
        constrained: false,
    };
    let steps = |kl_target: f32| {
        let mut cfg = config(Method::Mecl);
        cfg.mecl.kl_target = kl_target;
        let mut rng = rng::stream(7, 1);
        let norm = Normalisation::fit(&demo_states, &[0, 1]);
        let mut classifier = Classifier::new(
            cfg.classifier.clone(),
            vec![0, 1],
            norm,
            &backend::autodiff_device(),
            &mut rng,
        );
        let zeta0 = classifier.to_float();
        cfg.with_method(Method::Mecl)
            .learner()
            .update(
                &mut classifier,
                &zeta0,
                &mut LearnerState::default(),
                &input,
                &mut rng,
            )
            .stats
            .steps
    };
    let (bounded, unbounded) = (steps(10.0), steps(f32::INFINITY));
    assert_eq!(
        unbounded,
        60 * 5,
        "60 epochs of ⌈max(500, 1250) / 256⌉ = 5 steps"
    );
    assert!(
        bounded > 0 && bounded < unbounded,
        "early stop: {bounded} of {unbounded} steps"
    );
}

#[test]
fn mecl_takes_its_own_column_of_the_paper_table() {
    let pu = TrainConfig::builtin("point-obstacle").unwrap();
    let mecl = pu.with_method(Method::Mecl);
    assert_eq!((mecl.classifier.lr, mecl.ppo.penalty_weight), (0.005, 2.0));
    assert_eq!((pu.classifier.lr, pu.ppo.penalty_weight), (0.03, 1.0));
    // Saved and re-read, a MECL configuration stays the same.
    assert_eq!(
        TrainConfig::parse(&mecl.to_toml(), "saved", &[]).unwrap(),
        mecl
    );
    let bc = pu.with_method(Method::Bc);
    assert_eq!(
        (bc.classifier.clone(), bc.ppo.clone()),
        (pu.classifier.clone(), pu.ppo.clone())
    );
}

#[test]
fn pucl_stores_constrained_trajectories_and_reselects_their_lowest_zeta_states() {
    let s = setup();
    let demo_states: Vec<Vec<f32>> = s
        .demos
        .iter()
        .flat_map(|t| t.states.iter().cloned())
        .collect();
    let demo_returns: Vec<f32> = s.demos.iter().map(|t| t.episode_return).collect();
    // With label smoothing (off in the built-in configs) to check what it does to ζ.
    let mut cfg = config(Method::Pucl);
    cfg.pucl.label_smoothing = 0.05;
    let cfg = cfg.with_method(Method::Pucl);
    assert_eq!(cfg.classifier.label_smoothing, 0.05);
    let mut rng = rng::stream(7, 1);
    let norm = Normalisation::fit(&demo_states, &[0, 1]);
    let mut classifier = Classifier::new(
        cfg.classifier.clone(),
        vec![0, 1],
        norm,
        &backend::autodiff_device(),
        &mut rng,
    );
    let learner = cfg.with_method(Method::Pucl).learner();
    let mut state = LearnerState::default();
    let mut input = UpdateInput {
        iteration: 0,
        demo_states: &demo_states,
        samples: &s.samples,
        demo_of: &s.demo_of,
        demo_returns: &demo_returns,
        constrained: false,
    };
    let zeta0 = classifier.to_float();
    let first = learner.update(&mut classifier, &zeta0, &mut state, &input, &mut rng);
    assert!(state.trajectories.is_empty());
    // The passing trajectories (the five that roam) are negatives whole; nothing stored yet.
    let all_states: usize = s
        .samples
        .iter()
        .filter(|t| t.len() == 200)
        .map(|t| t.len())
        .sum();
    assert_eq!(first.negative_states, all_states);
    // Under a learned constraint the passing trajectories are stored whole (after the update) …
    input.iteration = 1;
    input.constrained = true;
    let second = learner.update(&mut classifier, &first.zeta, &mut state, &input, &mut rng);
    assert_eq!(second.negative_states, all_states);
    assert_eq!(state.trajectories.len(), 5);
    // … and from then on each contributes its lowest-ζ tenth under the current ζ.
    input.iteration = 2;
    let third = learner.update(&mut classifier, &second.zeta, &mut state, &input, &mut rng);
    let from_memory = third.negative_states - all_states;
    // (The 5 trajectories stored at iteration 1; those of iteration 2 are stored after the update.)
    let tenth: usize = state.trajectories.trajectories()[..5]
        .iter()
        .map(|t| (t.states.len() as f32 * 0.1).ceil() as usize)
        .sum();
    assert_eq!(from_memory, tenth);
    assert_eq!(state.trajectories.len(), 10);
    let second = third;
    // Label smoothing keeps ζ away from 0 and 1 (the logit stays near ±ln(0.95/0.05) ≈ ±2.9).
    let z_far = second.zeta.zeta(&[9.0, 0.5, 0.0]);
    let z_in = second.zeta.zeta(&[0.0, 0.0, 0.0]);
    assert!(z_far > 0.005 && z_far <= second.d, "band: ζ = {z_far}");
    assert!(z_in < 0.995 && z_in > second.d, "inside: ζ = {z_in}");
}
