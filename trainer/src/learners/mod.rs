//! Constraint learners behind one trait: the paper's PU learning with memory replay, and the
//! baselines it is compared with, all driven by the same policy learner and budget.
//!
//! | [`Method`]      | negatives (ζ → 0)                                        | threshold `d`       |
//! |-----------------|----------------------------------------------------------|---------------------|
//! | `pu`            | trajectories passing the policy filter ∪ the memory      | `0.5·f`             |
//! | `pu-no-memory`  | trajectories passing the policy filter                   | `0.5·f`             |
//! | `pucl`          | lowest-ζ states of each passing trajectory, re-selected every update from a trajectory memory | `0.5·f` |
//! | `mecl`          | every sampled trajectory, importance-weighted (MECL loss) | 0.5                 |
//! | `bc`            | every sampled trajectory (plain BCE)                     | 0.5                 |
//! | `bc2`           | every sampled trajectory (plain BCE)                     | 0.2                 |
//!
//! Demonstration states are the positives of every method. The learners are stateless apart from
//! what [`LearnerState`] holds (the memory), so a checkpoint needs nothing else.

mod bc;
mod mecl;
mod pu;
mod pucl;

use std::fmt;
use std::str::FromStr;

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::pu::classifier::TrainStats;
use crate::pu::trajectory_memory::TrajectoryMemory;
use crate::pu::{Classifier, FloatMlp, LabelFrequency, Memory};
use crate::trajectory::Trajectory;

pub use bc::Bc;
pub use mecl::{Mecl, MeclConfig};
pub use pu::Pu;
pub use pucl::{Pucl, PuclConfig};

/// Which constraint learner a run uses.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize,
)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// PU learning with constraint memory replay (the paper's method).
    #[default]
    Pu,
    /// PU learning without memory replay (the ablation).
    PuNoMemory,
    /// PU learning with a trajectory memory whose negatives are re-selected under the current ζ at
    /// every update, and label smoothing (this project's learner; see `learners/pucl.rs`).
    Pucl,
    /// Maximum-entropy constraint learning (Anwar et al.), the paper's main baseline.
    Mecl,
    /// Binary classification, demonstrations vs all policy samples, threshold 0.5.
    Bc,
    /// Binary classification with threshold 0.2 (the paper's appendix).
    Bc2,
}

impl Method {
    /// Every method, in the order of the paper's comparison.
    pub const ALL: [Method; 6] = [
        Method::Pu,
        Method::PuNoMemory,
        Method::Pucl,
        Method::Mecl,
        Method::Bc,
        Method::Bc2,
    ];

    /// The name used in configs, on the command line and in file names.
    pub fn name(self) -> &'static str {
        match self {
            Method::Pu => "pu",
            Method::PuNoMemory => "pu-no-memory",
            Method::Pucl => "pucl",
            Method::Mecl => "mecl",
            Method::Bc => "bc",
            Method::Bc2 => "bc2",
        }
    }

    /// A label for plots and tables.
    pub fn label(self) -> &'static str {
        match self {
            Method::Pu => "PU + memory",
            Method::PuNoMemory => "PU, no memory",
            Method::Pucl => "pucl (trajectory memory)",
            Method::Mecl => "MECL",
            Method::Bc => "BC (d = 0.5)",
            Method::Bc2 => "BC2 (d = 0.2)",
        }
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A method name that is none of [`Method::ALL`].
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown method '{0}' (known: {known})", known = Method::ALL.map(Method::name).join(", "))]
pub struct UnknownMethod(pub String);

impl FromStr for Method {
    type Err = UnknownMethod;

    fn from_str(s: &str) -> Result<Self, UnknownMethod> {
        Method::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| UnknownMethod(s.to_string()))
    }
}

/// What a learner keeps from one iteration to the next (saved in checkpoints).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LearnerState {
    /// The constraint memory (empty for methods without memory replay).
    pub memory: Memory,
    /// The trajectory memory of `pucl` (empty for the other methods).
    pub trajectories: TrajectoryMemory,
}

/// One iteration's data for a constraint update.
pub struct UpdateInput<'a> {
    /// Index of the iteration.
    pub iteration: usize,
    /// Every demonstration state (the positives).
    pub demo_states: &'a [Vec<f32>],
    /// The policy's sampled trajectories, each cut to the length of its reference (the demonstration,
    /// or the rest of it from the sampling start).
    pub samples: &'a [Trajectory],
    /// `samples[i]` started from sampling start `demo_of[i]` (with `starts_per_demo = 1`: from
    /// demonstration `demo_of[i]`'s start state).
    pub demo_of: &'a [usize],
    /// The reference return of each sampling start (the demonstration's return from there).
    pub demo_returns: &'a [f32],
    /// Whether the policy that produced `samples` trained under a learned constraint (false until
    /// the first constraint update has taken a step).
    pub constrained: bool,
}

/// The result of one constraint update.
#[derive(Clone, Debug)]
pub struct UpdateOutput {
    /// The classifier after the update (float copy).
    pub zeta: FloatMlp,
    /// Label frequency `f` (`2·d` for methods with a fixed threshold).
    pub f: f32,
    /// Decision threshold: infeasible where `ζ ≤ d`.
    pub d: f32,
    /// Trajectories whose states were used as negatives.
    pub used_trajectories: usize,
    /// States used as negatives this iteration (memory included).
    pub negative_states: usize,
    /// The negatives a PU-style update trained on (empty for MECL, whose loss is not demonstrations
    /// vs negatives); the loop keeps those of the last update that took gradient steps for the
    /// conservative verdict's members (`crate::conservative`).
    pub negatives: Vec<Vec<f32>>,
    /// Losses and step count of the update.
    pub stats: TrainStats,
}

/// A constraint learner: trains ζθ on one iteration's samples and says where its boundary lies.
pub trait ConstraintLearner: Send {
    /// Which method this is.
    fn method(&self) -> Method;

    /// One constraint update of `classifier` (whose current float copy is `zeta`).
    fn update(
        &self,
        classifier: &mut Classifier,
        zeta: &FloatMlp,
        state: &mut LearnerState,
        input: &UpdateInput<'_>,
        rng: &mut ChaCha8Rng,
    ) -> UpdateOutput;

    /// The label frequency and threshold `(f, d)` of a classifier (before any update, too).
    fn threshold(&self, zeta: &FloatMlp, demo_states: &[Vec<f32>]) -> (f32, f32);
}

/// The PU threshold of a classifier: `f` from its ζ on the demonstration states, `d = 0.5·f`.
fn pu_threshold(
    label_frequency: &LabelFrequency,
    zeta: &FloatMlp,
    demo_states: &[Vec<f32>],
) -> (f32, f32) {
    let f = label_frequency.resolve(&zeta.zetas(demo_states));
    (f, crate::pu::threshold::threshold(f))
}

/// The float copy after an update that took gradient steps, else the unchanged one.
fn updated(classifier: &Classifier, zeta: &FloatMlp, stats: &TrainStats) -> FloatMlp {
    if stats.steps > 0 {
        classifier.to_float()
    } else {
        zeta.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn method_names_round_trip() {
        for m in Method::ALL {
            assert_eq!(m.name().parse::<Method>().unwrap(), m);
            let v = toml::Value::try_from(m).unwrap();
            assert_eq!(v.as_str(), Some(m.name()));
        }
        assert!("mec"
            .parse::<Method>()
            .unwrap_err()
            .to_string()
            .contains("pu-no-memory"));
    }
}
