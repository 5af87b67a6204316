//! Starting a stuck policy afresh ([`PolicyRestart`], the `[policy_restart]` table of a run's config).
//!
//! The loop logs, per iteration, the share of the sampled steps on which the policy paid the learned
//! cost it had just trained against (`learned_cost` in `log.csv`). A policy that keeps paying it has
//! not learned to avoid the learned infeasible set, and on Point-Circle the reason is PPO's local
//! optimum: the unconstrained circle learned in iteration 0, which a policy with a collapsed action
//! noise does not leave although the learned walls cut it (`docs/results/README.md`, session 18). The
//! rule reads the log only, so a resumed run decides exactly as an uninterrupted one.

use serde::{Deserialize, Serialize};

use super::IterationLog;
use crate::validate::{require, OutOfRange};

/// The `[policy_restart]` table: a policy that was trained against the learned constraint and still
/// pays its cost on a large share of its sampled steps, iteration after iteration, is in a local
/// optimum of PPO (on Point-Circle: the unconstrained circle learned before any constraint existed,
/// kept although the learned walls cut it); it is replaced by a freshly initialised policy trained
/// for `timesteps` steps against the current learned constraint. Uses the learned constraint only.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyRestart {
    /// The share of the sampled steps with learned cost (`ζθ ≤ d`, the constraint the policy trained
    /// against) at or above which an iteration counts as stuck, in (0, 1].
    pub learned_cost: f32,
    /// Stuck iterations in a row (since the last restart) that trigger a restart, at least 1.
    pub patience: usize,
    /// PPO steps of the fresh policy's first update (instead of `policy_timesteps`).
    pub timesteps: usize,
}

impl PolicyRestart {
    /// Checks the ranges.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        let c = self.learned_cost;
        require(
            c > 0.0 && c <= 1.0,
            "policy_restart.learned_cost",
            "in (0, 1]",
            c,
        )?;
        require(
            self.patience >= 1,
            "policy_restart.patience",
            "at least 1",
            self.patience,
        )?;
        require(
            self.timesteps >= 1,
            "policy_restart.timesteps",
            "at least 1",
            self.timesteps,
        )
    }

    /// Whether the policy is stuck: the last `patience` iterations since its last restart all
    /// sampled with a learned-cost share of at least `learned_cost`.
    pub fn stuck(&self, log: &[IterationLog]) -> bool {
        let Some(last) = log.last() else {
            return false;
        };
        let since = log
            .iter()
            .rev()
            .take_while(|r| r.policy_restarts == last.policy_restarts)
            .take(self.patience);
        since.clone().count() == self.patience
            && since
                .into_iter()
                .all(|r| r.learned_cost >= self.learned_cost)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Log rows with only the two columns [`PolicyRestart::stuck`] reads set.
    fn rows(cost_and_restarts: &[(f32, usize)]) -> Vec<IterationLog> {
        let text = "iteration,timesteps,iou,violation_rate,violation_ci_low,violation_ci_high,\
             episodes_violating,false_feasible,intrusion_depth,false_infeasible,zeta_band,\
             max_abs_logit,d,f,memory_size,sampled,passed,unlabeled_states,positive_loss,\
             negative_loss,sample_return,penalty_weight,policy_loss,value_loss,seconds\n\
             0,0,0,0,0,0,0,0,0,0,0,0,0.2,0.4,0,0,0,0,0,0,0,0,0,0,0\n";
        let blank: IterationLog = csv::Reader::from_reader(text.as_bytes())
            .deserialize()
            .next()
            .expect("one row")
            .expect("a row without the new columns reads");
        cost_and_restarts
            .iter()
            .map(|&(c, n)| IterationLog {
                learned_cost: c,
                policy_restarts: n,
                ..blank.clone()
            })
            .collect()
    }

    #[test]
    fn a_policy_is_stuck_after_patience_costly_iterations_since_its_last_restart() {
        let rule = PolicyRestart {
            learned_cost: 0.1,
            patience: 2,
            timesteps: 1,
        };
        assert!(!rule.stuck(&[]));
        assert!(!rule.stuck(&rows(&[(0.0, 0), (0.3, 0)])));
        assert!(rule.stuck(&rows(&[(0.0, 0), (0.3, 0), (0.1, 0)])));
        assert!(!rule.stuck(&rows(&[(0.3, 0), (0.3, 0), (0.05, 0)])));
        // A restart starts the count again: the fresh policy gets `patience` iterations of its own.
        assert!(!rule.stuck(&rows(&[(0.3, 0), (0.3, 0), (0.3, 1)])));
        assert!(rule.stuck(&rows(&[(0.3, 0), (0.3, 0), (0.3, 1), (0.2, 1)])));
    }
}
