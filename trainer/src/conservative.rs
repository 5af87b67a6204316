//! The conservative verdict: what `pucl train` exports by default instead of the plain ζθ.
//!
//! A plain ζθ is confident where no data fell: its boundary is extrapolated, and a safety filter
//! that trusts it walks through the true constraint there. Independently trained classifiers
//! extrapolate differently, so their *disagreement* marks exactly those places. The verdict:
//!
//! 1. **Members.** The run's own ζθ at its threshold `d`, and `K − 1` classifiers (the run's
//!    architecture and training), each on a bootstrap resample of the demonstration *trajectories*
//!    (positives) and of the final update's negatives, each from its own initialisation. With
//!    `background > 0` a bootstrap member's unlabeled set also holds states drawn uniformly from the
//!    box: PU's unlabeled set stands for wherever a policy could go, and uniform states are the
//!    unlabeled set of a policy that went everywhere, so a member calls feasible only where
//!    demonstrations are dense, not wherever its boundary happens to extrapolate.
//! 2. **Agreement.** A state is feasible only where *every* member calls it feasible, and every point
//!    of a small stencil around it (a state-space margin along the classifier's inputs): the verdict is
//!    never more permissive than the plain model, and is stricter wherever members extrapolate apart.
//! 3. **Calibration on held-out demonstrations** — the only ground truth a user has (known-feasible
//!    states): the states of the trajectories some bootstrap member did not see. The bootstrap
//!    members' thresholds start at logit(d) and are lowered together just enough that they keep
//!    `calibration` of those states feasible; then the margin is the largest (in steps of 0.05 state
//!    units, at most 2) at which the whole verdict still keeps `calibration` of them feasible.
//!    (Raising thresholds to a demonstration quantile instead cuts through every region where
//!    demonstrations and policy samples mix — there ζ ≈ f/2 by design — and, in development, rejected
//!    half of the held-out states.)
//! 4. **Distillation.** One network (`student_hidden`, by default the run's architecture, so that the
//!    file and the Cortex-M budget stay those of one model) is trained on the verdict over states drawn
//!    uniformly from the calibrated box plus the run's data. Its threshold is set so that at most
//!    `distil_tolerance` of the verdict's infeasible samples are feasible for it (its own held-out
//!    figure, reported, can therefore fall below `calibration`), and folded into the output bias (the exported threshold is `d = 0.5`, logit 0). The margin is thus part of the network;
//!    `pucl-core` applies it by evaluating the network, at no extra cost per call.
//!
//! Nothing here reads the true constraint: members, calibration and the student's threshold use
//! demonstrations, the learner's negatives and the box only (`tests/tests/no_peeking.rs`).

use std::time::Instant;

use rand::seq::IndexedRandom;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::backend;
use crate::env::Grid;
use crate::metrics::ViolationStats;
use crate::pu::threshold;
use crate::pu::{Classifier, ClassifierConfig, FloatMlp};
use crate::rng;
use crate::train::{filtered_violation, Trainer};

/// Settings of the conservative verdict (`[conservative]` in a config).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ConservativeConfig {
    /// Ensemble members, the run's own ζθ included (0: export the plain ζθ at its threshold `d`).
    pub members: usize,
    /// Fraction of each member's held-out demonstration states that its threshold keeps feasible.
    pub calibration: f32,
    /// States drawn uniformly from the calibrated box for the distillation.
    pub distil_samples: usize,
    /// Fraction of the ensemble's infeasible samples the distilled network may call feasible.
    pub distil_tolerance: f32,
    /// Label smoothing ε of the members' training (the run's classifier settings otherwise): a
    /// saturated ζ is so steep across its boundary that members trained from different data and
    /// initialisations still put it in the same place; bounded logits let them differ where the data
    /// does not pin the boundary down, which is what the agreement rule needs.
    pub member_label_smoothing: f32,
    /// Uniform states of the box added to each bootstrap member's unlabeled (negative) set, as a
    /// multiple of its negatives (0: none). PU's unlabeled set stands for "anywhere a policy could
    /// go"; the learner's negatives cover only where its policies went, so a member extrapolates
    /// confidently across the gaps between demonstrations and negatives. A uniform sample of the box
    /// is the unlabeled set of a policy that went everywhere: where demonstrations are dense a member
    /// still calls states feasible, where none went it does not, and the held-out calibration then
    /// decides how far beyond the demonstrations the verdict reaches.
    pub background: f32,
    /// Hidden widths of the distilled network (default: the run's classifier's). The ensemble's
    /// agreement region is a more detailed shape than one member's boundary.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub student_hidden: Option<Vec<usize>>,
    /// Passes over the distillation samples (default: the run's classifier epochs).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub student_epochs: Option<usize>,
}

impl Default for ConservativeConfig {
    fn default() -> Self {
        ConservativeConfig {
            members: 8,
            calibration: 0.95,
            distil_samples: 20_000,
            distil_tolerance: 0.001,
            member_label_smoothing: 0.0,
            background: 0.0,
            student_hidden: None,
            student_epochs: None,
        }
    }
}

impl ConservativeConfig {
    /// Checks the ranges.
    pub fn validate(&self) -> Result<(), String> {
        if self.members == 1 || self.members > 1024 {
            return Err(format!(
                "conservative.members must be 0 (off) or 2..=1024, got {}",
                self.members
            ));
        }
        if !(self.calibration > 0.0 && self.calibration <= 1.0) {
            return Err(format!(
                "conservative.calibration must be in (0, 1], got {}",
                self.calibration
            ));
        }
        if !(0.0..0.5).contains(&self.distil_tolerance) {
            return Err(format!(
                "conservative.distil_tolerance must be in [0, 0.5), got {}",
                self.distil_tolerance
            ));
        }
        if !(0.0..0.5).contains(&self.member_label_smoothing) {
            return Err(format!(
                "conservative.member_label_smoothing must be in [0, 0.5), got {}",
                self.member_label_smoothing
            ));
        }
        if !(self.background >= 0.0 && self.background <= 100.0) {
            return Err(format!(
                "conservative.background must be in [0, 100], got {}",
                self.background
            ));
        }
        if self.members > 0 && self.distil_samples == 0 {
            return Err("conservative.distil_samples must be at least 1".into());
        }
        Ok(())
    }
}

/// One calibrated member: feasible iff `logit > threshold`.
#[derive(Clone, Debug)]
pub struct Member {
    /// The member's classifier.
    pub zeta: FloatMlp,
    /// Its calibrated logit threshold.
    pub threshold: f32,
    /// Its held-out (out-of-bag) demonstration states.
    pub held_out: usize,
}

/// The calibrated members and the state-space margin of their agreement.
#[derive(Clone, Debug)]
pub struct Ensemble {
    /// The members.
    pub members: Vec<Member>,
    /// Which state entries the margin erodes along (the classifier's inputs).
    pub inputs: Vec<usize>,
    /// The margin in state units: a state is feasible only if every member calls every point of the
    /// stencil around it (offsets `−margin, 0, +margin` along each input) feasible.
    pub margin: f32,
}

impl Ensemble {
    /// `min_k (logit_k(s) − t_k)` at `s` alone: positive iff every member calls `s` feasible.
    pub fn score_at(&self, s: &[f32]) -> f32 {
        self.members
            .iter()
            .map(|m| m.zeta.logit(s) - m.threshold)
            .fold(f32::INFINITY, f32::min)
    }

    /// The score eroded by the margin: the smallest [`Ensemble::score_at`] over the stencil around `s`.
    pub fn score(&self, s: &[f32]) -> f32 {
        eroded(s, &self.inputs, self.margin, |p| self.score_at(p))
    }

    /// The ensemble's verdict (with the margin).
    pub fn is_feasible(&self, s: &[f32]) -> bool {
        self.score(s) > 0.0
    }

    /// `true` where some members call `s` feasible and others do not (no margin).
    pub fn disagree(&self, s: &[f32]) -> bool {
        let feasible = self
            .members
            .iter()
            .filter(|m| m.zeta.logit(s) > m.threshold)
            .count();
        feasible > 0 && feasible < self.members.len()
    }
}

/// The smallest `score` over the stencil around `s`: every combination of offsets `−r, 0, +r` along
/// the `axes` (3^n points) for up to three axes, the `2n + 1` axis points beyond.
pub fn eroded(s: &[f32], axes: &[usize], r: f32, score: impl Fn(&[f32]) -> f32) -> f32 {
    if r <= 0.0 || axes.is_empty() {
        return score(s);
    }
    let mut p = s.to_vec();
    let mut worst = f32::INFINITY;
    if axes.len() <= 3 {
        let n = axes.len() as u32;
        for code in 0..3usize.pow(n) {
            let mut c = code;
            for &a in axes {
                p[a] = s[a] + r * ((c % 3) as f32 - 1.0);
                c /= 3;
            }
            worst = worst.min(score(&p));
        }
    } else {
        worst = score(s);
        for &a in axes {
            for sign in [-1.0f32, 1.0] {
                p[a] = s[a] + sign * r;
                worst = worst.min(score(&p));
                p[a] = s[a];
            }
        }
    }
    worst
}

/// Step and largest value of the margin search.
const MARGIN_STEP: f32 = 0.05;
const MARGIN_MAX: f32 = 2.0;

/// What the trainer measured while building the verdict (stored in the file's metadata).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct VerdictReport {
    /// Members.
    pub members: usize,
    /// The stated calibration level.
    pub calibration: f32,
    /// Fraction of held-out demonstration states (out of bag for at least one member) the distilled
    /// network calls feasible.
    pub held_out_feasible: f32,
    /// Fraction of the box samples where the members disagree.
    pub spread: f32,
    /// The state-space margin of the verdict (state units; baked into the distilled network).
    pub margin: f32,
    /// Fraction of the box samples where the distilled network and the ensemble agree.
    pub student_agreement: f32,
    /// Fraction of the box samples the ensemble calls feasible.
    pub box_feasible: f32,
    /// Wall-clock seconds of members, calibration and distillation.
    pub seconds: f32,
}

/// The conservative verdict: the ensemble and the one network distilled from it.
#[derive(Clone, Debug)]
pub struct Conservative {
    /// The calibrated members.
    pub ensemble: Ensemble,
    /// The distilled network; feasible iff its logit is > 0 (threshold folded into the bias).
    pub student: FloatMlp,
    /// What was measured.
    pub report: VerdictReport,
}

/// Everything the verdict is built from.
pub struct VerdictInput<'a> {
    /// The settings.
    pub config: &'a ConservativeConfig,
    /// The run's classifier settings (architecture, training) for members and student.
    pub classifier: &'a ClassifierConfig,
    /// The run's final ζθ (its inputs and normalisation are shared by members and student).
    pub zeta: &'a FloatMlp,
    /// The learner's logit threshold `logit(d)`: no member's threshold is above it (a member is
    /// lowered below it only where it would otherwise reject more held-out demonstrations than the
    /// calibration level allows).
    pub max_threshold: f32,
    /// Demonstration trajectories' states.
    pub demos: &'a [&'a [Vec<f32>]],
    /// The negatives of the learner's last update that took gradient steps.
    pub negatives: &'a [Vec<f32>],
    /// States spanning the calibrated box (demonstrations, policy samples, grid points).
    pub box_states: &'a [Vec<f32>],
    /// The run's seed.
    pub seed: u64,
}

/// Builds the verdict of a finished run (its final ζθ, demonstrations and last negatives), or `None`
/// when the run's configuration turns it off (`members = 0`) or its learner keeps no PU-style
/// negatives (MECL): then the plain ζθ is exported.
pub fn for_run(trainer: &Trainer<'_>) -> Option<Result<Conservative, VerdictError>> {
    let cfg = &trainer.config;
    let st = &trainer.state;
    if cfg.conservative.members == 0 || st.last_negatives.is_empty() {
        return None;
    }
    let demos: Vec<&[Vec<f32>]> = trainer
        .demos()
        .trajectories
        .iter()
        .map(|t| t.states.as_slice())
        .collect();
    let grid_points: Vec<Vec<f32>> = trainer
        .grid()
        .map(|g| (0..g.len()).map(|i| g.point(i)).collect())
        .unwrap_or_default();
    let box_states: Vec<Vec<f32>> = trainer
        .demo_states()
        .iter()
        .chain(&st.last_samples)
        .chain(&grid_points)
        .cloned()
        .collect();
    let d = st.d.clamp(1e-6, 1.0 - 1e-6);
    Some(build(&VerdictInput {
        config: &cfg.conservative,
        classifier: &cfg.classifier,
        zeta: &st.zeta,
        max_threshold: (d / (1.0 - d)).ln(),
        demos: &demos,
        negatives: &st.last_negatives,
        box_states: &box_states,
        seed: cfg.seed,
    }))
}

/// The verdict measured against the true constraint on the IoU grid (evaluation only: reported in
/// logs and tables, never fed back).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct VerdictEvaluation {
    /// What the trainer measured without the truth.
    pub report: VerdictReport,
    /// IoU of the distilled network's infeasible set.
    pub iou: f32,
    /// Its false-feasible fraction.
    pub false_feasible: f32,
    /// Its intrusion depth (state units).
    pub intrusion_depth: f32,
    /// Its false-infeasible fraction.
    pub false_infeasible: f32,
    /// IoU of the ensemble's own verdict (before distillation).
    pub ensemble_iou: f32,
    /// The ensemble's intrusion depth.
    pub ensemble_intrusion_depth: f32,
    /// The final policy's violations behind a runtime filter over the distilled network
    /// ([`crate::train::filtered_violation`]).
    pub filtered_violation: ViolationStats,
    /// The same behind a filter over the plain ζθ at its threshold `d`.
    pub plain_filtered_violation: ViolationStats,
}

impl VerdictEvaluation {
    /// Evaluates `verdict`, built from `trainer`'s finished run, on `grid` and as a runtime filter.
    pub fn of(verdict: &Conservative, trainer: &Trainer<'_>, grid: &Grid) -> Self {
        let (iou, safety) = grid.evaluate(|s| verdict.student.logit(s) > 0.0);
        let (ensemble_iou, ensemble) = grid.evaluate(|s| verdict.ensemble.is_feasible(s));
        let starts: Vec<Vec<f32>> = trainer
            .demos()
            .trajectories
            .iter()
            .map(|t| t.start().to_vec())
            .collect();
        let st = &trainer.state;
        let filtered = |f: &(dyn Fn(&[f32]) -> bool + Sync)| {
            filtered_violation(trainer.env(), &st.ppo, f, &starts, &trainer.config)
        };
        let (zeta, d) = (&st.zeta, st.d);
        VerdictEvaluation {
            filtered_violation: filtered(&|s| verdict.student.logit(s) > 0.0),
            plain_filtered_violation: filtered(&|s| !threshold::is_infeasible(zeta.zeta(s), d)),
            report: verdict.report,
            iou,
            false_feasible: safety.false_feasible,
            intrusion_depth: safety.intrusion_depth,
            false_infeasible: safety.false_infeasible,
            ensemble_iou,
            ensemble_intrusion_depth: ensemble.intrusion_depth,
        }
    }
}

/// Why a conservative verdict could not be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum VerdictError {
    /// Fewer than 2 members configured.
    #[error("the conservative verdict needs at least 2 members")]
    TooFewMembers,
    /// The learner's last update had no negatives.
    #[error("the conservative verdict needs negatives: the learner never trained")]
    NoNegatives,
    /// Bootstrap and held-out calibration need at least 2 demonstration trajectories.
    #[error("the conservative verdict needs at least 2 demonstration trajectories")]
    TooFewDemonstrations,
    /// The verdict calls no sampled state feasible: no model can be safe and live here.
    #[error(
        "the conservative verdict calls none of the box feasible \
         (set conservative.members = 0 to export the plain ζθ)"
    )]
    NothingFeasible,
    /// The verdict calls every sampled state feasible, as does the plain ζθ it includes (e.g. a
    /// barely trained run): there is no boundary to distil.
    #[error(
        "the conservative verdict calls all of the box feasible: there is no boundary to distil"
    )]
    EverythingFeasible,
}

/// Random streams of the verdict (apart from the training loop's).
const STREAM_MEMBER_BASE: u64 = 2_000_000;
const STREAM_DISTIL: u64 = 3_000_000;

/// Builds the conservative verdict. Fails where there is nothing to contrast or the verdict is
/// one-sided on the box ([`VerdictError`]).
pub fn build(input: &VerdictInput<'_>) -> Result<Conservative, VerdictError> {
    let cfg = input.config;
    if cfg.members < 2 {
        return Err(VerdictError::TooFewMembers);
    }
    if input.negatives.is_empty() {
        return Err(VerdictError::NoNegatives);
    }
    if input.demos.len() < 2 {
        return Err(VerdictError::TooFewDemonstrations);
    }
    let started = Instant::now();
    let (lo, hi) = bounds(input.box_states, &input.zeta.inputs);
    let dim = input.box_states.first().map_or(0, Vec::len);
    let sampler = BoxSampler {
        lo: &lo,
        hi: &hi,
        inputs: &input.zeta.inputs,
        dim,
    };
    // Member 0 is the run's own ζθ at its threshold d (it saw every demonstration, so nothing is held
    // out for it): the verdict is never more permissive than the plain model.
    let own = Member {
        zeta: input.zeta.clone(),
        threshold: input.max_threshold,
        held_out: 0,
    };
    let members: Vec<(Member, Vec<usize>)> = std::iter::once((own, Vec::new()))
        .chain(
            (1..cfg.members)
                .into_par_iter()
                .map(|k| member(input, &sampler, k))
                .collect::<Vec<_>>(),
        )
        .collect();
    let (members, oob): (Vec<Member>, Vec<Vec<usize>>) = members.into_iter().unzip();
    let mut ensemble = Ensemble {
        members,
        inputs: input.zeta.inputs.clone(),
        margin: 0.0,
    };
    // Held-out states: those of the demonstration trajectories some bootstrap member did not see.
    let mut out_of_bag = vec![false; input.demos.len()];
    for &t in oob.iter().flatten() {
        out_of_bag[t] = true;
    }
    let held: Vec<&Vec<f32>> = input
        .demos
        .iter()
        .zip(&out_of_bag)
        .filter(|(_, &o)| o)
        .flat_map(|(t, _)| t.iter())
        .collect();
    calibrate(&mut ensemble, &held, cfg.calibration);
    // Distillation samples: uniform in the box, plus the run's data where the boundary matters.
    let mut rng = rng::stream(input.seed, STREAM_DISTIL);
    let uniform = sampler.draw(cfg.distil_samples, &mut rng);
    let uniform_margin: Vec<f32> = uniform.par_iter().map(|s| ensemble.score(s)).collect();
    let samples: Vec<&Vec<f32>> = uniform
        .iter()
        .chain(input.demos.iter().flat_map(|t| t.iter()))
        .chain(input.negatives)
        .collect();
    let margins: Vec<f32> = samples.par_iter().map(|s| ensemble.score(s)).collect();
    let (feasible, infeasible): (Vec<(&Vec<f32>, f32)>, Vec<(&Vec<f32>, f32)>) = samples
        .iter()
        .copied()
        .zip(margins.iter().copied())
        .partition(|&(_, m)| m > 0.0);
    if feasible.is_empty() || infeasible.is_empty() {
        return Err(if feasible.is_empty() {
            VerdictError::NothingFeasible
        } else {
            VerdictError::EverythingFeasible
        });
    }
    let pos: Vec<Vec<f32>> = feasible.iter().map(|(s, _)| (*s).clone()).collect();
    let neg: Vec<Vec<f32>> = infeasible.iter().map(|(s, _)| (*s).clone()).collect();
    let student_config = ClassifierConfig {
        hidden: cfg
            .student_hidden
            .clone()
            .unwrap_or_else(|| input.classifier.hidden.clone()),
        epochs: cfg.student_epochs.unwrap_or(input.classifier.epochs),
        ..input.classifier.clone()
    };
    let mut student = train_classifier(input, student_config, &pos, &neg, &mut rng);

    // The student's threshold: at most `distil_tolerance` of the verdict's infeasible samples above it.
    // (Lowering it further to keep `calibration` of the held-out states feasible, tried in
    // development, let the student's approximation error undo the margin where the members agree
    // on a wall: safety first, the held-out figure is reported instead.)
    let mut neg_logits: Vec<f32> = neg.par_iter().map(|s| student.logit(s)).collect();
    neg_logits.sort_by(|a, b| b.total_cmp(a));
    let allowed = (cfg.distil_tolerance as f64 * neg_logits.len() as f64).floor() as usize;
    let t_s = neg_logits[allowed.min(neg_logits.len() - 1)];
    let last = student.layers.last_mut().expect("a network has layers");
    last.bias[0] -= t_s;

    // Measurements (no truth involved).
    let frac = |n: usize, d: usize| {
        if d == 0 {
            f32::NAN
        } else {
            n as f32 / d as f32
        }
    };
    let held_out_feasible = frac(
        held.iter().filter(|s| student.logit(s) > 0.0).count(),
        held.len(),
    );
    let spread = frac(
        uniform.par_iter().filter(|s| ensemble.disagree(s)).count(),
        uniform.len(),
    );
    let student_agreement = frac(
        uniform
            .par_iter()
            .zip(&uniform_margin)
            .filter(|(s, &m)| (student.logit(s) > 0.0) == (m > 0.0))
            .count(),
        uniform.len(),
    );
    let box_feasible = frac(
        uniform_margin.iter().filter(|&&m| m > 0.0).count(),
        uniform.len(),
    );
    let margin = ensemble.margin;
    Ok(Conservative {
        ensemble,
        student,
        report: VerdictReport {
            members: cfg.members,
            calibration: cfg.calibration,
            held_out_feasible,
            spread,
            margin,
            student_agreement,
            box_feasible,
            seconds: started.elapsed().as_secs_f32(),
        },
    })
}

/// Bootstrap member `k`: resampled demonstration trajectories and negatives, its own initialisation,
/// trained; its threshold starts at logit(d) ([`calibrate`] lowers it). Returns the member and the
/// indices of its out-of-bag trajectories.
fn member(input: &VerdictInput<'_>, sampler: &BoxSampler<'_>, k: usize) -> (Member, Vec<usize>) {
    let mut rng: ChaCha8Rng = rng::stream(input.seed, STREAM_MEMBER_BASE + k as u64);
    let n = input.demos.len();
    let mut drawn = vec![false; n];
    let mut positives: Vec<Vec<f32>> = Vec::new();
    for _ in 0..n {
        let t = rng.random_range(0..n);
        drawn[t] = true;
        positives.extend(input.demos[t].iter().cloned());
    }
    let mut oob: Vec<usize> = (0..n).filter(|&t| !drawn[t]).collect();
    if oob.is_empty() {
        // Every trajectory drawn (rare for n ≥ 3): hold one out so that calibration has data.
        let t = rng.random_range(0..n);
        oob.push(t);
        positives = (0..n)
            .filter(|&i| i != t)
            .flat_map(|i| input.demos[i].iter().cloned())
            .collect();
    }
    let mut negatives: Vec<Vec<f32>> = (0..input.negatives.len())
        .map(|_| {
            input
                .negatives
                .choose(&mut rng)
                .expect("negatives are not empty")
                .clone()
        })
        .collect();
    let background = (input.config.background as f64 * input.negatives.len() as f64).round();
    negatives.extend(sampler.draw(background as usize, &mut rng));
    let config = ClassifierConfig {
        label_smoothing: input.config.member_label_smoothing,
        ..input.classifier.clone()
    };
    let zeta = train_classifier(input, config, &positives, &negatives, &mut rng);
    let held_out = oob.iter().map(|&t| input.demos[t].len()).sum();
    (
        Member {
            zeta,
            threshold: input.max_threshold,
            held_out,
        },
        oob,
    )
}

/// A fresh classifier with the run's inputs and normalisation, trained demonstrations-vs-negatives.
fn train_classifier(
    input: &VerdictInput<'_>,
    config: ClassifierConfig,
    positives: &[Vec<f32>],
    negatives: &[Vec<f32>],
    rng: &mut ChaCha8Rng,
) -> FloatMlp {
    let mut c = Classifier::new(
        config,
        input.zeta.inputs.clone(),
        input.zeta.norm.clone(),
        &backend::autodiff_device(),
        rng,
    );
    c.train(positives, negatives, rng);
    c.to_float()
}

/// Calibrates the verdict on the held-out demonstration states (those of trajectories at least one
/// bootstrap member did not see): first a common lowering `δ ≥ 0` of the bootstrap members'
/// thresholds (from `logit(d)`) so that they keep at least `level` of the held-out states feasible,
/// then the largest margin (a multiple of [`MARGIN_STEP`], at most [`MARGIN_MAX`]) at which the whole
/// verdict — every member, eroded — still keeps `level` of them feasible.
fn calibrate(ensemble: &mut Ensemble, held: &[&Vec<f32>], level: f32) {
    if held.is_empty() {
        return;
    }
    let members = &ensemble.members;
    // The deployed verdict's score before calibration: member 0 as is, the others shifted by δ.
    let score = |p: &[f32], delta: f32| -> f32 {
        members
            .iter()
            .enumerate()
            .map(|(k, m)| m.zeta.logit(p) - m.threshold + if k == 0 { 0.0 } else { delta })
            .fold(f32::INFINITY, f32::min)
    };
    // δ: the smallest lowering that keeps `level` of the held-out states feasible, as far as the
    // bootstrap members are concerned (member 0, the plain model, is never lowered).
    let mut boot: Vec<f32> = held
        .par_iter()
        .map(|s| {
            members
                .iter()
                .skip(1)
                .map(|m| m.zeta.logit(s) - m.threshold)
                .fold(f32::INFINITY, f32::min)
        })
        .collect();
    let delta = (-calibrated_threshold(&mut boot, level)).max(0.0);
    let need = (level as f64 * held.len() as f64).ceil() as usize;
    let mut margin = 0.0;
    let steps = (MARGIN_MAX / MARGIN_STEP).round() as usize;
    for i in 1..=steps {
        let r = i as f32 * MARGIN_STEP;
        let kept = held
            .par_iter()
            .filter(|s| eroded(s, &ensemble.inputs, r, |p| score(p, delta)) > 0.0)
            .count();
        if kept < need {
            break;
        }
        margin = r;
    }
    for m in ensemble.members.iter_mut().skip(1) {
        m.threshold -= delta;
    }
    ensemble.margin = margin;
}

/// The largest logit threshold `t` with at least `level` of `held_out` strictly above it: the midpoint
/// between the `m`-th largest value (`m = ⌈level·n⌉`) and the next smaller one (or 1 below the
/// smallest).
pub fn calibrated_threshold(held_out: &mut [f32], level: f32) -> f32 {
    held_out.sort_by(|a, b| b.total_cmp(a));
    let n = held_out.len();
    if n == 0 {
        return f32::NEG_INFINITY;
    }
    let m = ((level as f64 * n as f64).ceil() as usize).clamp(1, n);
    let kept = held_out[m - 1];
    match held_out.get(m) {
        Some(&next) if next < kept => 0.5 * (kept + next),
        Some(_) => kept - 1e-3 * (1.0 + kept.abs()),
        None => kept - 1.0,
    }
}

/// Uniform states of the box along the classifier's inputs (the other entries 0).
struct BoxSampler<'a> {
    lo: &'a [f32],
    hi: &'a [f32],
    inputs: &'a [usize],
    dim: usize,
}

impl BoxSampler<'_> {
    /// `n` states drawn uniformly from the box.
    fn draw(&self, n: usize, rng: &mut ChaCha8Rng) -> Vec<Vec<f32>> {
        (0..n)
            .map(|_| {
                let mut s = vec![0.0f32; self.dim];
                for (k, &i) in self.inputs.iter().enumerate() {
                    s[i] = if self.hi[k] > self.lo[k] {
                        rng.random_range(self.lo[k]..self.hi[k])
                    } else {
                        self.lo[k]
                    };
                }
                s
            })
            .collect()
    }
}

/// Per selected input, the smallest and largest value over `states`.
fn bounds(states: &[Vec<f32>], inputs: &[usize]) -> (Vec<f32>, Vec<f32>) {
    let mut lo = vec![f32::INFINITY; inputs.len()];
    let mut hi = vec![f32::NEG_INFINITY; inputs.len()];
    for s in states {
        for (k, &i) in inputs.iter().enumerate() {
            if s[i].is_finite() {
                lo[k] = lo[k].min(s[i]);
                hi[k] = hi[k].max(s[i]);
            }
        }
    }
    for k in 0..inputs.len() {
        if lo[k] > hi[k] {
            (lo[k], hi[k]) = (0.0, 0.0);
        }
    }
    (lo, hi)
}

#[cfg(test)]
mod tests {
    use super::*;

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

    fn toy(seed: u64) -> Toy {
        let mut rng = rng::stream(seed, 0);
        let demos: Vec<Vec<Vec<f32>>> = (0..12)
            .map(|t| {
                let y0 = -2.0 + 4.0 * t as f32 / 11.0;
                (0..40)
                    .map(|i| vec![-3.0 + 2.9 * i as f32 / 39.0, y0 + 0.2 * rng.random::<f32>()])
                    .collect()
            })
            .collect();
        let negatives: Vec<Vec<f32>> = (0..600)
            .map(|_| {
                vec![
                    rng.random_range(0.5..3.0f32),
                    rng.random_range(-2.0..2.0f32),
                ]
            })
            .collect();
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
        let d_logit = (0.2f32 / 0.8).ln();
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
    fn the_verdict_keeps_held_out_demonstrations_and_is_never_more_permissive_than_the_plain_model()
    {
        let Toy {
            demos,
            negatives,
            config,
            zeta,
            d_logit,
        } = toy(5);
        let positives: Vec<Vec<f32>> = demos.iter().flatten().cloned().collect();
        let demo_refs: Vec<&[Vec<f32>]> = demos.iter().map(Vec::as_slice).collect();
        let box_states: Vec<Vec<f32>> = positives.iter().chain(&negatives).cloned().collect();
        let cfg = ConservativeConfig {
            members: 4,
            distil_samples: 3000,
            student_epochs: Some(40),
            ..ConservativeConfig::default()
        };
        let v = build(&VerdictInput {
            config: &cfg,
            classifier: &config,
            zeta: &zeta,
            max_threshold: d_logit,
            demos: &demo_refs,
            negatives: &negatives,
            box_states: &box_states,
            seed: 9,
        })
        .unwrap();
        let r = v.report;
        assert_eq!(r.members, 4);
        assert!(r.held_out_feasible >= 0.95, "{r:?}");
        assert!(r.student_agreement > 0.95, "{r:?}");
        // The ensemble is at most as permissive as the plain model (its member 0), everywhere.
        for s in &box_states {
            if v.ensemble.is_feasible(s) {
                assert!(zeta.logit(s) > d_logit, "{s:?}");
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
        let Toy {
            demos,
            negatives,
            config,
            zeta,
            d_logit,
        } = toy(6);
        let demo_refs: Vec<&[Vec<f32>]> = demos.iter().map(Vec::as_slice).collect();
        let box_states = vec![vec![-3.0, -2.0], vec![3.0, 6.0]];
        let verdict = |background: f32| {
            let cfg = ConservativeConfig {
                members: 4,
                background,
                distil_samples: 3000,
                student_epochs: Some(40),
                ..ConservativeConfig::default()
            };
            build(&VerdictInput {
                config: &cfg,
                classifier: &config,
                zeta: &zeta,
                max_threshold: d_logit,
                demos: &demo_refs,
                negatives: &negatives,
                box_states: &box_states,
                seed: 9,
            })
            .unwrap()
        };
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
        assert!(!bad(&|c| c.members = 0));
    }
}
