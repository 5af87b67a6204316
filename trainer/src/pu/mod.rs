//! Positive-unlabeled constraint learning — the paper's contribution, one idea per module:
//!
//! - [`classifier`]: ζθ(s), the labeled-vs-unlabeled MLP trained with BCE;
//! - [`multi_start`]: ζθ's fit from several initialisations, the lowest training loss kept;
//! - [`threshold`]: the label frequency `f` and the decision threshold `d = 0.5·f`;
//! - [`policy_filter`]: which sampled trajectories count as unlabeled, `r(τ) ≥ (1 + α)·r_demo`;
//! - [`memory`]: constraint memory replay of the lowest-ζ infeasible states of each iteration;
//! - [`trajectory_memory`]: the `pucl` learner's memory of whole trajectories, whose negatives are
//!   re-selected under the current ζ at every update.
//!
//! [`LearnedCost`] turns a trained ζθ into the cost `c_θ(s) = 1[ζθ(s) ≤ d]` of PPO-penalty.

pub mod classifier;
pub mod memory;
pub mod multi_start;
pub mod policy_filter;
pub mod threshold;
pub mod trajectory_memory;

use serde::{Deserialize, Serialize};

use crate::cost::Cost;
use crate::env::Environment;
pub use classifier::{Classifier, ClassifierConfig, FloatMlp};
pub use memory::Memory;
pub use threshold::LabelFrequency;

/// The PU-specific hyperparameters (the paper's table: α, d (via f), N_m).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PuConfig {
    /// Policy filter weight α: a trajectory is unlabeled data when `r(τ) ≥ (1 + α)·r_demo`.
    pub alpha: f32,
    /// Label frequency `f` (a number in (0, 1]) or `"max-demo"` to estimate it; `d = 0.5·f`.
    pub label_frequency: LabelFrequency,
    /// Memory fraction `N_m`: each iteration stores the lowest-ζ `1/N_m` of its infeasible states
    /// (the no-memory ablation is the method `pu-no-memory`).
    pub memory_fraction: f32,
}

/// The learned constraint as a PPO cost: 1 where `ζθ(s) ≤ d`, else 0.
#[derive(Clone, Debug)]
pub struct LearnedCost {
    /// The float classifier.
    pub zeta: FloatMlp,
    /// The decision threshold.
    pub d: f32,
}

impl Cost for LearnedCost {
    fn cost(&self, env: &dyn Environment, states: &[f32]) -> Vec<f32> {
        states
            .chunks_exact(env.state_dim())
            .map(|s| threshold::is_infeasible(self.zeta.zeta(s), self.d) as u8 as f32)
            .collect()
    }
}
