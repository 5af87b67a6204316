//! Building the verdict: bootstrap members, calibration, distillation into one network.

use std::time::Instant;

use rand::seq::IndexedRandom;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::boundary::boundary_states;
use super::calibrate::calibrate;
use super::config::ConservativeConfig;
use super::ensemble::{Ensemble, Member};
use super::sampler::{bounds, BoxSampler};
use crate::backend;
use crate::pu::{Classifier, ClassifierConfig, FloatMlp};
use crate::rng;

/// What the trainer measured while building the verdict (stored in the file's metadata).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct VerdictReport {
    /// Members (with vote peers: they count too).
    pub members: usize,
    /// The stated calibration level.
    pub calibration: f32,
    /// Fraction of held-out demonstration states (out of bag for at least one member) the distilled
    /// network calls feasible.
    pub held_out_feasible: f32,
    /// Fraction of the box samples where the members disagree.
    pub spread: f32,
    /// The state-space margin of the verdict (state units; baked into the distilled network); with
    /// cells, the margin of the cells without one of their own.
    pub margin: f32,
    /// The smallest and the largest margin over the cells (both `margin` with one cell; NaN in
    /// figures recorded before cells existed).
    #[serde(default = "nan_pair")]
    pub margin_range: [f32; 2],
    /// Fraction of the box samples where the distilled network and the ensemble agree.
    pub student_agreement: f32,
    /// Fraction of the box samples the ensemble calls feasible.
    pub box_feasible: f32,
    /// Wall-clock seconds of members, calibration and distillation.
    pub seconds: f32,
    /// Fraction of the demonstrations' start states the distilled network calls feasible (NaN in
    /// figures recorded before it was measured). Below 1, a robot started where a demonstration
    /// started cannot move behind the filter: `pucl train` warns.
    #[serde(default = "crate::metrics::nan")]
    pub starts_feasible: f32,
}

fn nan_pair() -> [f32; 2] {
    [f32::NAN; 2]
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
    /// The final ζθ of the run's vote peers at their thresholds (`vote = K`: `K − 1` of them; empty
    /// for a run alone): with `zeta` they are the verdict's voters, which decide by majority.
    pub peers: &'a [Member],
    /// The learner's logit threshold `logit(d)`: no member's threshold is above it (a member is
    /// lowered below it only where it would otherwise reject more held-out demonstrations than the
    /// calibration level allows).
    pub max_threshold: f32,
    /// Demonstration trajectories' states.
    pub demos: &'a [&'a [Vec<f32>]],
    /// The negatives of the learner's last update that took gradient steps (with vote peers: of
    /// every run's, pooled).
    pub negatives: &'a [Vec<f32>],
    /// How many negatives each bootstrap member draws from `negatives` (and uniform box states:
    /// `background` times as many): the run's own count, so that a vote's pooled negatives do not
    /// shift the members' balance of demonstrations against negatives.
    pub member_negatives: usize,
    /// States spanning the calibrated box (demonstrations, policy samples, grid points).
    pub box_states: &'a [Vec<f32>],
    /// The run's seed.
    pub seed: u64,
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
/// Jitter of the boundary pairs, as a fraction of the box's width per input.
const BOUNDARY_STEP: f32 = 0.02;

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
    // out for it), followed by its vote peers': their majority is the learner's verdict, and the
    // whole verdict is never more permissive than it.
    let own = Member {
        zeta: input.zeta.clone(),
        threshold: input.max_threshold,
        held_out: 0,
    };
    let voters = 1 + input.peers.len();
    let members: Vec<(Member, Vec<usize>)> = std::iter::once((own, Vec::new()))
        .chain(input.peers.iter().map(|p| (p.clone(), Vec::new())))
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
        voters,
        inputs: input.zeta.inputs.clone(),
        margin: 0.0,
        cells: None,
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
    let cells = (cfg.margin_cells > 1).then(|| (lo.clone(), hi.clone(), cfg.margin_cells));
    calibrate(&mut ensemble, &held, cfg.calibration, cells);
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
    type Scored<'s> = Vec<(&'s Vec<f32>, f32)>;
    let (feasible, infeasible): (Scored<'_>, Scored<'_>) = samples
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
    let mut pos: Vec<Vec<f32>> = feasible.iter().map(|(s, _)| (*s).clone()).collect();
    let neg: Vec<Vec<f32>> = infeasible.iter().map(|(s, _)| (*s).clone()).collect();
    let wanted = (cfg.distil_boundary as f64 * cfg.distil_samples as f64).round() as usize;
    let edge = boundary_states(
        &sampler,
        BOUNDARY_STEP,
        wanted,
        &|s| ensemble.is_feasible(s),
        &mut rng,
    );
    let (edge_pos, edge_neg): (Vec<_>, Vec<_>) = edge.into_iter().partition(|&(_, f)| f);
    pos.extend(edge_pos.into_iter().map(|(s, _)| s));
    let train_neg: Vec<Vec<f32>> = neg
        .iter()
        .cloned()
        .chain(edge_neg.into_iter().map(|(s, _)| s))
        .collect();
    let student_config = ClassifierConfig {
        hidden: cfg
            .student_hidden
            .clone()
            .unwrap_or_else(|| input.classifier.hidden.clone()),
        epochs: cfg.student_epochs.unwrap_or(input.classifier.epochs),
        ..input.classifier.clone()
    };
    // The student, trained in rounds of `student_epochs` until it agrees with the ensemble on
    // `distil_agreement` of the uniform samples (at most `distil_rounds` rounds).
    let mut trainee = fresh_classifier(input, student_config, &mut rng);
    let mut round = 0;
    let (student, student_agreement) = loop {
        trainee.train(&pos, &train_neg, &mut rng);
        round += 1;
        let student = thresholded(trainee.to_float(), &neg, cfg.distil_tolerance);
        let agreement = agreement(&student, &uniform, &uniform_margin);
        if round >= cfg.distil_rounds.max(1) || agreement >= cfg.distil_agreement {
            break (student, agreement);
        }
    };

    // Measurements (no truth involved).
    let frac = crate::metrics::fraction;
    let held_out_feasible = frac(
        held.iter().filter(|s| student.logit(s) > 0.0).count(),
        held.len(),
    );
    let spread = frac(
        uniform.par_iter().filter(|s| ensemble.disagree(s)).count(),
        uniform.len(),
    );
    let box_feasible = frac(
        uniform_margin.iter().filter(|&&m| m > 0.0).count(),
        uniform.len(),
    );
    let starts_feasible = frac(
        input
            .demos
            .iter()
            .filter_map(|t| t.first())
            .filter(|s| student.logit(s) > 0.0)
            .count(),
        input.demos.len(),
    );
    let margin = ensemble.margin;
    let margin_range = ensemble.cells.as_ref().map_or([margin; 2], |c| {
        c.margins
            .iter()
            .fold([f32::INFINITY, f32::NEG_INFINITY], |[a, b], &m| {
                [a.min(m), b.max(m)]
            })
    });
    Ok(Conservative {
        ensemble,
        student,
        report: VerdictReport {
            members: cfg.members + input.peers.len(),
            calibration: cfg.calibration,
            held_out_feasible,
            spread,
            margin,
            margin_range,
            student_agreement,
            box_feasible,
            seconds: started.elapsed().as_secs_f32(),
            starts_feasible,
        },
    })
}

/// `student` with its threshold folded into the output bias: at most `tolerance` of the verdict's
/// infeasible samples `neg` above it. (Lowering it further to keep `calibration` of the held-out
/// states feasible, tried in development, let the student's approximation error undo the margin where
/// the members agree on a wall: safety first, the held-out figure is reported instead.)
fn thresholded(mut student: FloatMlp, neg: &[Vec<f32>], tolerance: f32) -> FloatMlp {
    let mut neg_logits: Vec<f32> = neg.par_iter().map(|s| student.logit(s)).collect();
    neg_logits.sort_by(|a, b| b.total_cmp(a));
    let allowed = (tolerance as f64 * neg_logits.len() as f64).floor() as usize;
    let t_s = neg_logits[allowed.min(neg_logits.len() - 1)];
    let last = student.layers.last_mut().expect("a network has layers");
    last.bias[0] -= t_s;
    student
}

/// Fraction of `samples` where `student` (feasible iff logit > 0) and the ensemble (feasible iff its
/// eroded score, `margins`, is > 0) agree.
fn agreement(student: &FloatMlp, samples: &[Vec<f32>], margins: &[f32]) -> f32 {
    crate::metrics::fraction(
        samples
            .par_iter()
            .zip(margins)
            .filter(|(s, &m)| (student.logit(s) > 0.0) == (m > 0.0))
            .count(),
        samples.len(),
    )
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
    let mut negatives: Vec<Vec<f32>> = (0..input.member_negatives)
        .map(|_| {
            input
                .negatives
                .choose(&mut rng)
                .expect("negatives are not empty")
                .clone()
        })
        .collect();
    let background = (input.config.background as f64 * input.member_negatives as f64).round();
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
    let mut c = fresh_classifier(input, config, rng);
    c.train(positives, negatives, rng);
    c.to_float()
}

/// An untrained classifier with the run's inputs and normalisation.
fn fresh_classifier(
    input: &VerdictInput<'_>,
    config: ClassifierConfig,
    rng: &mut ChaCha8Rng,
) -> Classifier {
    Classifier::new(
        config,
        input.zeta.inputs.clone(),
        input.zeta.norm.clone(),
        &backend::autodiff_device(),
        rng,
    )
}
