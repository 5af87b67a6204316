//! `pucl`: PU learning that keeps no early mistakes. The project's learner, beside the paper's `pu`.
//!
//! Differences from the paper's method (why: `docs/results/README.md`, Point-Circle seed 1):
//! - the memory holds whole trajectories that passed the policy filter
//!   ([`TrajectoryMemory`](crate::pu::trajectory_memory)), and nothing is stored from samples of a
//!   policy that trained without a learned constraint (iteration 0's unconstrained circles are used
//!   once, never replayed);
//! - this iteration's passing trajectories are negatives whole (`fresh = "passing"`, the default: the
//!   paper's PU step; `"all"` takes every sample, as BC2); from every stored trajectory the negatives
//!   are re-selected `reselect_rounds` times per update: its lowest-ζ `negative_fraction` under the
//!   *current* ζ — so a state wrongly called infeasible once leaves the
//!   negatives as soon as other states of its trajectory look more infeasible, instead of staying a
//!   negative for ever as in the paper's state memory;
//! - a first fit of ζθ that separates nothing can be refitted from fresh initialisations
//!   (`[pucl] first_fit_starts`, [`multi_start`](crate::pu::multi_start)): every later update
//!   warm-starts from it, and such a fit is otherwise never recovered;
//! - optional label smoothing (`[pucl] label_smoothing`, applied to the classifier by
//!   [`TrainConfig::with_method`](crate::config::TrainConfig::with_method)) keeps ζ from saturating;
//!   it is off by default because it cost IoU in the development runs (`docs/results/README.md`).
//!
//! The threshold is the paper's `d = 0.5·f`.

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{
    pu_threshold, updated, ConstraintLearner, LearnerState, Method, UpdateInput, UpdateOutput,
};
use crate::pu::classifier::TrainStats;
use crate::pu::trajectory_memory::lowest_fraction;
use crate::pu::{multi_start, policy_filter, Classifier, FloatMlp, PuConfig};
use crate::validate::{require, OutOfRange};

/// The `[pucl]` table: the learner's own settings (α, f come from `[pu]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PuclConfig {
    /// The fraction of each stored trajectory's states (lowest ζ first) that are negatives, in (0, 1].
    pub negative_fraction: f32,
    /// How many times the negatives are re-selected during one update (the classifier's epochs are
    /// split evenly between the rounds).
    pub reselect_rounds: usize,
    /// Label smoothing ε of the classifier for `pucl` runs.
    pub label_smoothing: f32,
    /// Hidden widths of ζθ for `pucl` runs; `None`: `classifier.hidden`.
    pub hidden: Option<Vec<usize>>,
    /// Learning rate of ζθ for `pucl` runs; `None`: `classifier.lr`.
    pub lr: Option<f64>,
    /// Sampling starts per demonstration for `pucl` runs (the states along each demonstration the
    /// policy is sampled from, [`Demonstrations::sampling_starts`](crate::demos::Demonstrations::sampling_starts));
    /// `None`: the top-level `starts_per_demo`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub starts_per_demo: Option<usize>,
    /// Which of this iteration's samples are negatives whole: `all` (every sampled trajectory, as
    /// BC2) or `passing` (those passing the policy filter, as the paper's PU step). The memory always
    /// takes the passing ones only.
    pub fresh: Fresh,
    /// Fits of ζθ's first update (before which no constraint was learned) when the first one
    /// separates nothing: the run's own and `first_fit_starts − 1` fresh ones, the lowest training
    /// loss kept ([`multi_start`]). 1: no refit.
    #[serde(skip_serializing_if = "crate::skip::is_one")]
    pub first_fit_starts: usize,
    /// The first fit separates nothing when its balanced training BCE is at least this fraction of
    /// `2·ln 2` (a network that separates nothing), in [0, 1] (0: always refit). Not written while
    /// `first_fit_starts` is 1.
    #[serde(skip_serializing_if = "is_default_refit_loss")]
    pub refit_loss: f32,
}

fn is_default_refit_loss(v: &f32) -> bool {
    *v == REFIT_LOSS
}

/// The default [`PuclConfig::refit_loss`]: 90 % of `2·ln 2`. The 40 successful first fits of the
/// committed and development Point-Circle runs ended at ≤ 1.15 (≤ 83 %), the two failed ones at
/// 1.32 and 1.34 (≥ 95 %).
pub const REFIT_LOSS: f32 = 0.9;

/// This iteration's negatives ([`PuclConfig::fresh`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Fresh {
    /// Every sampled trajectory.
    All,
    /// The trajectories that pass the policy filter.
    #[default]
    Passing,
}

impl Default for PuclConfig {
    fn default() -> Self {
        PuclConfig {
            negative_fraction: 0.1,
            reselect_rounds: 2,
            label_smoothing: 0.0,
            hidden: None,
            lr: None,
            starts_per_demo: None,
            fresh: Fresh::Passing,
            first_fit_starts: 1,
            refit_loss: REFIT_LOSS,
        }
    }
}

impl PuclConfig {
    /// Checks the ranges.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        let f = self.negative_fraction;
        require(
            f > 0.0 && f <= 1.0,
            "pucl.negative_fraction",
            "in (0, 1]",
            f,
        )?;
        let r = self.reselect_rounds;
        require(r >= 1, "pucl.reselect_rounds", "at least 1", r)?;
        let n = self.first_fit_starts;
        require(n >= 1, "pucl.first_fit_starts", "at least 1", n)?;
        let g = self.refit_loss;
        require((0.0..=1.0).contains(&g), "pucl.refit_loss", "in [0, 1]", g)?;
        if let Some(k) = self.starts_per_demo {
            require(k >= 1, "pucl.starts_per_demo", "at least 1", k)?;
        }
        let s = self.label_smoothing;
        require(
            (0.0..0.5).contains(&s),
            "pucl.label_smoothing",
            "in [0, 0.5)",
            s,
        )
    }
}

/// The `pucl` learner.
#[derive(Clone, Debug)]
pub struct Pucl {
    /// α and f.
    pub pu: PuConfig,
    /// The learner's own settings.
    pub config: PuclConfig,
}

impl ConstraintLearner for Pucl {
    fn method(&self) -> Method {
        Method::Pucl
    }

    fn update(
        &self,
        classifier: &mut Classifier,
        zeta: &FloatMlp,
        state: &mut LearnerState,
        input: &UpdateInput<'_>,
        rng: &mut ChaCha8Rng,
    ) -> UpdateOutput {
        let returns: Vec<f32> = input.samples.iter().map(|t| t.episode_return).collect();
        let passing =
            policy_filter::passing(&returns, input.demo_of, input.demo_returns, self.pu.alpha);
        if passing.is_empty() && self.config.fresh == Fresh::Passing {
            // No new evidence: ζθ stays as it is (as for `pu`; retraining on old data only drifts).
            let (f, d) = self.threshold(zeta, input.demo_states);
            return UpdateOutput {
                zeta: zeta.clone(),
                f,
                d,
                used_trajectories: 0,
                negative_states: 0,
                negatives: Vec::new(),
                stats: TrainStats::default(),
            };
        }
        // This iteration's samples are negatives whole (all of them, or the passing ones: `fresh`);
        // each earlier stored trajectory contributes its lowest-ζ fraction under the current ζ.
        let fresh: Vec<Vec<f32>> = match self.config.fresh {
            Fresh::All => input
                .samples
                .iter()
                .flat_map(|t| t.states.iter().cloned())
                .collect(),
            Fresh::Passing => passing
                .iter()
                .flat_map(|&i| input.samples[i].states.iter().cloned())
                .collect(),
        };
        let stored: Vec<&[Vec<f32>]> = state
            .trajectories
            .trajectories()
            .iter()
            .map(|t| t.states.as_slice())
            .collect();

        let fit = |c: &mut Classifier, rng: &mut ChaCha8Rng| {
            self.fit_rounds(c, zeta, &fresh, &stored, input, rng)
        };
        // The first fit (a fresh network, before any constraint) is refitted if it separates nothing.
        let starts = if input.constrained {
            1
        } else {
            self.config.first_fit_starts
        };
        let ((current, stats), negatives, _) = multi_start::refit_if_failed(
            classifier,
            starts,
            self.config.refit_loss,
            input.demo_states,
            rng,
            fit,
        );
        // Memory writes only under a learned constraint: samples of a policy that trained without one
        // are used once, never replayed.
        if input.constrained {
            for &i in &passing {
                state
                    .trajectories
                    .push(input.iteration, input.samples[i].states.clone());
            }
        }
        let (f, d) = self.threshold(&current, input.demo_states);
        UpdateOutput {
            zeta: current,
            f,
            d,
            used_trajectories: passing.len(),
            negative_states: negatives.len(),
            negatives,
            stats,
        }
    }

    fn threshold(&self, zeta: &FloatMlp, demo_states: &[Vec<f32>]) -> (f32, f32) {
        pu_threshold(&self.pu.label_frequency, zeta, demo_states)
    }
}

impl Pucl {
    /// One update's training: the classifier's epochs split into `reselect_rounds` rounds, each on
    /// `fresh` plus (under a learned constraint) the lowest-ζ fraction of every `stored` trajectory
    /// under the ζ the previous round left. Returns the new float copy with the losses, and the
    /// negatives of the last round.
    fn fit_rounds(
        &self,
        classifier: &mut Classifier,
        zeta: &FloatMlp,
        fresh: &[Vec<f32>],
        stored: &[&[Vec<f32>]],
        input: &UpdateInput<'_>,
        rng: &mut ChaCha8Rng,
    ) -> ((FloatMlp, TrainStats), Vec<Vec<f32>>) {
        let rounds = self.config.reselect_rounds.max(1);
        let epochs = classifier.config().epochs;
        let mut current = zeta.clone();
        let mut stats = TrainStats::default();
        let mut negatives = fresh.to_vec();
        for r in 0..rounds {
            let round_epochs = epochs / rounds + usize::from(r < epochs % rounds);
            if round_epochs == 0 {
                continue;
            }
            negatives.truncate(fresh.len());
            if input.constrained {
                negatives.extend(select_lowest(
                    &current,
                    stored,
                    self.config.negative_fraction,
                ));
            }
            let s = classifier.train_epochs(input.demo_states, &negatives, round_epochs, rng);
            stats = TrainStats {
                steps: stats.steps + s.steps,
                ..s
            };
            current = updated(classifier, &current, &s);
        }
        ((current, stats), negatives)
    }
}

/// From each stored trajectory, its lowest-ζ `fraction` of states under the current ζ (by rank, not
/// by threshold: a remembered region keeps its negatives while its ζ drifts up, and a state leaves
/// the negatives as soon as other states of its trajectory look more infeasible). Ranked by ζ, so
/// states where ζ rounds to 0 in f32 (logit below ≈ −88) tie and are taken in trajectory order; ranking
/// by the logit would not tie, but changes committed Point-Obstacle runs (docs/results/README.md,
/// session 18), so it waits for the next re-run of that comparison.
fn select_lowest(zeta: &FloatMlp, pool: &[&[Vec<f32>]], fraction: f32) -> Vec<Vec<f32>> {
    pool.iter()
        .flat_map(|t| {
            let z = zeta.zetas(t);
            lowest_fraction(&z, fraction)
                .into_iter()
                .map(|i| t[i].clone())
                .collect::<Vec<_>>()
        })
        .collect()
}
