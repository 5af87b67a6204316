//! Tests of the conservative verdict on toy data.

use rand::RngExt;

use super::*;
use crate::backend;
use crate::config::TrainConfig;
use crate::pu::{Classifier, ClassifierConfig, FloatMlp};
use crate::rng;

#[test]
fn calibration_keeps_the_stated_fraction_above_the_threshold() {
    let mut v: Vec<f32> = (0..100).map(|i| i as f32).collect();
    let t = calibrated_threshold(&mut v, 0.95);
    assert_eq!(v.iter().filter(|&&x| x > t).count(), 95);
    assert!((t - 4.5).abs() < 1e-6, "between 4 and 5, got {t}");
    let mut all = vec![3.0, 1.0, 2.0];
    let t = calibrated_threshold(&mut all, 1.0);
    assert!(t < 1.0 && all.iter().all(|&x| x > t));
    let mut ties = vec![1.0; 10];
    let t = calibrated_threshold(&mut ties, 0.5);
    assert!(t < 1.0, "ties stay feasible together");
}

/// A 2-D toy: 12 demonstration trajectories in x < 0, y ∈ [−2, 2.2], 600 unlabeled states in
/// x ∈ [0.5, 3], y ∈ [−2, 2], and the plain ζθ trained on them.
struct Toy {
    demos: Vec<Vec<Vec<f32>>>,
    negatives: Vec<Vec<f32>>,
    config: ClassifierConfig,
    zeta: FloatMlp,
    d_logit: f32,
}

/// The settings of the tests' small verdicts (4 members, 3,000 distillation samples, 40 student
/// epochs), then `f`.
fn small(f: impl FnOnce(&mut ConservativeConfig)) -> ConservativeConfig {
    let mut cfg = ConservativeConfig {
        members: 4,
        distil_samples: 3000,
        student_epochs: Some(40),
        ..ConservativeConfig::default()
    };
    f(&mut cfg);
    cfg
}

impl Toy {
    /// Its demonstration states followed by its unlabeled states (the box of most tests).
    fn data_box(&self) -> Vec<Vec<f32>> {
        self.demos
            .iter()
            .flatten()
            .chain(&self.negatives)
            .cloned()
            .collect()
    }

    /// The verdict of this toy's data with `cfg` over `box_states` (seed 9).
    fn verdict(&self, cfg: &ConservativeConfig, box_states: &[Vec<f32>]) -> Conservative {
        let demo_refs: Vec<&[Vec<f32>]> = self.demos.iter().map(Vec::as_slice).collect();
        build(&VerdictInput {
            config: cfg,
            classifier: &self.config,
            zeta: &self.zeta,
            peers: &[],
            max_threshold: self.d_logit,
            demos: &demo_refs,
            negatives: &self.negatives,
            member_negatives: self.negatives.len(),
            box_states,
            seed: 9,
        })
        .unwrap()
    }
}

fn toy(seed: u64) -> Toy {
    toy_from(seed, |rng| {
        (0..600)
            .map(|_| {
                vec![
                    rng.random_range(0.5..3.0f32),
                    rng.random_range(-2.0..2.0f32),
                ]
            })
            .collect()
    })
}

/// [`toy`]'s demonstrations with other unlabeled states.
fn toy_from(seed: u64, negatives: impl Fn(&mut rand_chacha::ChaCha8Rng) -> Vec<Vec<f32>>) -> Toy {
    let mut rng = rng::stream(seed, 0);
    let demos: Vec<Vec<Vec<f32>>> = (0..12)
        .map(|t| {
            let y0 = -2.0 + 4.0 * t as f32 / 11.0;
            (0..40)
                .map(|i| vec![-3.0 + 2.9 * i as f32 / 39.0, y0 + 0.2 * rng.random::<f32>()])
                .collect()
        })
        .collect();
    let negatives = negatives(&mut rng);
    let config = ClassifierConfig {
        hidden: vec![8],
        lr: 0.03,
        epochs: 30,
        batch_size: 128,
        leaky_slope: 0.01,
        label_smoothing: 0.0,
        weight_decay: 0.0,
    };
    let positives: Vec<Vec<f32>> = demos.iter().flatten().cloned().collect();
    let norm = crate::pu::classifier::Normalisation::fit(&positives, &[0, 1]);
    let mut plain = Classifier::new(
        config.clone(),
        vec![0, 1],
        norm,
        &backend::autodiff_device(),
        &mut rng,
    );
    plain.train(&positives, &negatives, &mut rng);
    let zeta = plain.to_float();
    let d_logit = pucl_core::threshold_logit(0.2);
    Toy {
        demos,
        negatives,
        config,
        zeta,
        d_logit,
    }
}

/// A 2-D toy: demonstrations in x < 0 (feasible: x < 0.5), unlabeled states over x ∈ [−3, 3].
#[test]
fn the_verdict_keeps_held_out_demonstrations_and_is_never_more_permissive_than_the_plain_model() {
    let toy = toy(5);
    let box_states = toy.data_box();
    let v = toy.verdict(&small(|_| {}), &box_states);
    let r = v.report;
    assert_eq!(r.members, 4);
    assert!(r.held_out_feasible >= 0.95, "{r:?}");
    assert!(r.student_agreement > 0.95, "{r:?}");
    assert_eq!(r.starts_feasible, 1.0, "{r:?}");
    // The ensemble is at most as permissive as the plain model (its member 0), everywhere.
    for s in &box_states {
        if v.ensemble.is_feasible(s) {
            assert!(toy.zeta.logit(s) > toy.d_logit, "{s:?}");
        }
    }
    // It learned the side: the unlabeled half is infeasible, the demonstrated half feasible.
    assert!(v.student.logit(&[2.0, 0.0]) < 0.0);
    assert!(v.student.logit(&[-2.0, 0.0]) > 0.0);
}

/// Demonstrations and negatives fill y ∈ [−2, 2]; the box reaches y = 6, where no data fell. Without
/// background every member extrapolates the wall and calls (−2, 5) feasible; with it, the members
/// call it infeasible while the demonstrated (−2, 0) stays feasible.
#[test]
fn background_makes_the_verdict_infeasible_where_no_data_fell() {
    let toy = toy(6);
    let box_states = vec![vec![-3.0, -2.0], vec![3.0, 6.0]];
    let verdict = |background: f32| toy.verdict(&small(|c| c.background = background), &box_states);
    let (unseen, seen) = ([-2.0f32, 5.0], [-2.0f32, 0.0]);
    let without = verdict(0.0);
    assert!(without.ensemble.is_feasible(&unseen) && without.ensemble.is_feasible(&seen));
    let with = verdict(2.0);
    assert!(!with.ensemble.is_feasible(&unseen), "{:?}", with.report);
    assert!(with.ensemble.is_feasible(&seen), "{:?}", with.report);
    assert!(with.report.held_out_feasible >= 0.9, "{:?}", with.report);
}

#[test]
fn config_ranges() {
    assert!(ConservativeConfig::default().validate().is_ok());
    let bad = |f: &dyn Fn(&mut ConservativeConfig)| {
        let mut c = ConservativeConfig::default();
        f(&mut c);
        c.validate().is_err()
    };
    assert!(bad(&|c| c.members = 1));
    assert!(bad(&|c| c.calibration = 0.0));
    assert!(bad(&|c| c.calibration = 1.5));
    assert!(bad(&|c| c.distil_tolerance = 0.5));
    assert!(bad(&|c| c.background = -1.0));
    assert!(bad(&|c| c.background = f32::NAN));
    assert!(bad(&|c| c.distil_agreement = 1.5));
    assert!(bad(&|c| c.distil_rounds = 0));
    assert!(bad(&|c| c.margin_cells = 0));
    assert!(bad(&|c| c.margin_cells = 33));
    assert!(!bad(&|c| c.margin_cells = 4));
    assert!(!bad(&|c| c.members = 0));
    assert!(bad(&|c| c.policy_timesteps = 100_000_001));
    assert!(!bad(&|c| c.policy_timesteps = 100_000));
}

/// `policy_start` is written only when it is not the default, and a saved `fresh` loads back
/// (Point-Obstacle's built-in config keeps the default; Point-Circle's sets `fresh`).
#[test]
fn policy_start_is_written_only_when_fresh() {
    let pc = TrainConfig::builtin("point-circle").unwrap();
    assert_eq!(pc.conservative.policy_start, PolicyStart::Fresh);
    let mut config = TrainConfig::builtin("point-obstacle").unwrap();
    assert_eq!(config.conservative.policy_start, PolicyStart::Final);
    assert!(!config.to_toml().contains("policy_start"));
    config.conservative.policy_start = PolicyStart::Fresh;
    let text = config.to_toml();
    assert!(text.contains("policy_start = \"fresh\""), "{text}");
    assert_eq!(TrainConfig::parse(&text, "saved", &[]).unwrap(), config);
}

/// Boundary states of the half-plane verdict `x < 0.3` in the box [−1, 1]²: both sides of the line,
/// all within the jitter of it, at most as many as asked; none asked, none drawn.
#[test]
fn boundary_states_straddle_the_verdict_change() {
    let (lo, hi) = ([-1.0f32, -1.0], [1.0f32, 1.0]);
    let sampler = sampler::BoxSampler {
        lo: &lo,
        hi: &hi,
        inputs: &[0, 1],
        dim: 2,
    };
    let mut r = rng::stream(4, 0);
    let feasible = |s: &[f32]| s[0] < 0.3;
    let edge = boundary::boundary_states(&sampler, 0.02, 400, &feasible, &mut r);
    assert!(edge.len() > 100 && edge.len() <= 400, "{}", edge.len());
    let step = 0.02 * 2.0;
    assert!(edge.iter().all(|(s, _)| (s[0] - 0.3).abs() <= step + 1e-6));
    assert!(edge.iter().all(|(s, f)| feasible(s) == *f));
    let inside = edge.iter().filter(|(_, f)| *f).count();
    assert!(inside > 0 && inside < edge.len());
    assert!(boundary::boundary_states(&sampler, 0.02, 0, &feasible, &mut r).is_empty());
}

#[test]
fn cells_partition_the_box_and_hold_states_outside_it_in_the_nearest_cell() {
    let cells = super::ensemble::Cells {
        lo: vec![0.0, -1.0],
        hi: vec![4.0, 1.0],
        per_axis: 4,
        margins: vec![0.0; 16],
    };
    let inputs = [0, 2];
    let at = |x: f32, y: f32| cells.index(&[x, 99.0, y], &inputs);
    assert_eq!(at(0.0, -1.0), 0);
    assert_eq!(at(0.99, 0.0), 2);
    assert_eq!(at(1.0, -1.0), 4);
    assert_eq!(at(3.99, 0.99), 15);
    assert_eq!(
        at(4.0, 1.0),
        15,
        "the upper bounds belong to the last cells"
    );
    assert_eq!(at(-5.0, -7.0), 0);
    assert_eq!(at(9.0, 0.6), 15);
    assert_eq!(at(f32::NAN, 0.6), 3);
}

/// Two walls: along the top the negatives lie right above the demonstrations (y ∈ [2.3, 3]), on the
/// right they keep a gap (x ≥ 1.5), so the plain wall there lies far beyond the demonstrations
/// (x ≤ −0.1). The one margin is set by the tight top wall; margins of their own let the cells of the
/// demonstrations erode the right wall back towards them — never below the one margin, and without
/// rejecting a demonstration state the one margin keeps.
#[test]
fn cell_margins_pull_an_extrapolated_wall_back_to_the_demonstrations() {
    let toy = toy_from(5, |rng| {
        let mut v: Vec<Vec<f32>> = (0..400)
            .map(|_| {
                vec![
                    rng.random_range(1.5..3.0f32),
                    rng.random_range(-2.0..2.0f32),
                ]
            })
            .collect();
        v.extend((0..400).map(|_| {
            vec![
                rng.random_range(-3.0..-0.1f32),
                rng.random_range(2.3..3.0f32),
            ]
        }));
        v
    });
    let positives: Vec<Vec<f32>> = toy.demos.iter().flatten().cloned().collect();
    let box_states = toy.data_box();
    let verdict = |k: usize| toy.verdict(&small(|c| c.margin_cells = k), &box_states);
    let one = verdict(1);
    let cells = verdict(3);
    assert_eq!(one.report.margin_range, [one.report.margin; 2]);
    assert!(one.ensemble.cells.is_none());
    let [lo, hi] = cells.report.margin_range;
    assert_eq!(
        cells.report.margin, one.report.margin,
        "the one margin is unchanged"
    );
    assert!(
        lo >= cells.report.margin && hi > cells.report.margin,
        "{:?}",
        cells.report
    );
    // The wall along y: the largest feasible x, with the one margin and with the cells'.
    let wall = |v: &Conservative, y: f32| {
        (0..=400)
            .map(|i| -3.0 + 6.0 * i as f32 / 400.0)
            .filter(|&x| v.ensemble.is_feasible(&[x, y]))
            .fold(f32::NEG_INFINITY, f32::max)
    };
    for y in [-1.0f32, 0.0, 1.0] {
        let (w1, wc) = (wall(&one, y), wall(&cells, y));
        assert!(
            wc < w1,
            "y {y}: one margin {w1}, cells {wc}; {:?} {:?}",
            cells.report,
            cells.ensemble.cells
        );
    }
    // Every demonstration state the one-margin ensemble keeps, the cells' keeps.
    for s in &positives {
        if one.ensemble.is_feasible(s) {
            assert!(cells.ensemble.is_feasible(s), "{s:?}");
        }
    }
}

/// A student distilled for one round of few epochs agrees less with the ensemble than one trained
/// again until it reaches the asked agreement (or the rounds run out); a student that agrees after its
/// first round is not trained again (the same network).
#[test]
fn distillation_rounds_train_the_student_until_it_agrees() {
    let toy = toy(5);
    let box_states = toy.data_box();
    let verdict = |agreement: f32, rounds: usize| {
        let cfg = small(|c| {
            c.student_epochs = Some(2);
            c.distil_agreement = agreement;
            c.distil_rounds = rounds;
        });
        toy.verdict(&cfg, &box_states)
    };
    let one = verdict(0.0, 1);
    let more = verdict(1.0, 6);
    assert!(
        more.report.student_agreement > one.report.student_agreement,
        "{:?} vs {:?}",
        more.report,
        one.report
    );
    let reached = verdict(0.5, 6);
    assert_eq!(reached.student.layers, one.student.layers);
}
