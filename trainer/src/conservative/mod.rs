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
//!    units, at most 2) at which the whole verdict still keeps `calibration` of them feasible. With
//!    `margin_cells > 1` the box is divided into cells and each cell with enough held-out states
//!    widens its own margin beyond that one for as long as it rejects none of its held-out states
//!    that the one margin keeps: one margin is set where the members' boundary runs closest to the
//!    demonstrations, and elsewhere — along a wall the demonstrations ride with no negative near it —
//!    the boundary can lie far beyond them.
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

mod boundary;
mod build;
mod calibrate;
pub mod config;
mod ensemble;
mod evaluate;
mod sampler;
#[cfg(test)]
mod tests;

pub use build::{build, Conservative, VerdictError, VerdictInput, VerdictReport};
pub use calibrate::calibrated_threshold;
pub use config::{ConservativeConfig, PolicyStart};
pub use ensemble::{eroded, Ensemble, Member};
pub use evaluate::{VerdictEvaluation, VoteFigures};

use crate::train::Trainer;
use crate::vote::Peer;

/// Builds the verdict of a finished run (its final ζθ, demonstrations and last negatives, and its
/// vote `peers`' final ζθ, negatives and samples; `peers` is empty for a run alone), or `None`
/// when the run's configuration turns it off (`members = 0`) or its learner keeps no PU-style
/// negatives (MECL): then the plain ζθ is exported.
pub fn for_run(
    trainer: &Trainer<'_>,
    peers: &[Peer],
) -> Option<Result<Conservative, VerdictError>> {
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
        .chain(peers.iter().flat_map(|p| &p.samples))
        .chain(&grid_points)
        .cloned()
        .collect();
    let logit_d = |d: f32| pucl_core::threshold_logit(d.clamp(1e-6, 1.0 - 1e-6));
    let voters: Vec<Member> = peers
        .iter()
        .map(|p| Member {
            zeta: p.zeta.clone(),
            threshold: logit_d(p.d),
            held_out: 0,
        })
        .collect();
    let negatives: Vec<Vec<f32>> = std::iter::once(&st.last_negatives)
        .chain(peers.iter().map(|p| &p.negatives))
        .flatten()
        .cloned()
        .collect();
    Some(build(&VerdictInput {
        config: &cfg.conservative,
        classifier: &cfg.classifier,
        zeta: &st.zeta,
        peers: &voters,
        max_threshold: logit_d(st.d),
        demos: &demos,
        negatives: &negatives,
        member_negatives: st.last_negatives.len(),
        box_states: &box_states,
        seed: cfg.seed,
    }))
}
