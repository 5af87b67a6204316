//! Trajectory memory with re-selected negatives (the `pucl` learner's memory).
//!
//! The paper's [memory](super::memory) stores *states*, labelled once, by the classifier of the
//! iteration that stored them; a state wrongly called infeasible then stays a negative for ever (on
//! Point-Circle 28–65 % of the final memory came from iteration 0, written under a policy that had no
//! constraint yet). This memory stores whole *trajectories* that passed the policy filter and decides
//! afresh, at every constraint update, which of their states are negatives: those the *current*
//! classifier calls infeasible, at most the lowest-ζ fraction of each trajectory. The PU premise behind
//! it: a trajectory that beats its demonstration contains at least one infeasible state, not only
//! infeasible states.

use serde::{Deserialize, Serialize};

/// One stored trajectory.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StoredTrajectory {
    /// Iteration at which it was sampled.
    pub iteration: usize,
    /// Its states (full environment states).
    pub states: Vec<Vec<f32>>,
}

/// Trajectories that passed the policy filter under a learned constraint, oldest first.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryMemory {
    trajectories: Vec<StoredTrajectory>,
}

impl TrajectoryMemory {
    /// An empty memory.
    pub fn new() -> Self {
        Self::default()
    }

    /// Stores one trajectory.
    pub fn push(&mut self, iteration: usize, states: Vec<Vec<f32>>) {
        if !states.is_empty() {
            self.trajectories
                .push(StoredTrajectory { iteration, states });
        }
    }

    /// The stored trajectories, oldest first.
    pub fn trajectories(&self) -> &[StoredTrajectory] {
        &self.trajectories
    }

    /// Number of stored trajectories.
    pub fn len(&self) -> usize {
        self.trajectories.len()
    }

    /// `true` when nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.trajectories.is_empty()
    }

    /// Number of stored states over all trajectories.
    pub fn state_count(&self) -> usize {
        self.trajectories.iter().map(|t| t.states.len()).sum()
    }
}

/// Indices of the `⌈fraction · n⌉` lowest `scores` (at least one when `n > 0`), lowest first; ties are
/// broken by position and NaN ranks lowest (most infeasible), so the result is deterministic.
pub fn lowest_fraction(scores: &[f32], fraction: f32) -> Vec<usize> {
    if scores.is_empty() {
        return Vec::new();
    }
    let key = |i: usize| {
        if scores[i].is_nan() {
            f32::NEG_INFINITY
        } else {
            scores[i]
        }
    };
    let mut order: Vec<usize> = (0..scores.len()).collect();
    order.sort_by(|&a, &b| key(a).total_cmp(&key(b)).then(a.cmp(&b)));
    let keep =
        ((scores.len() as f32 * fraction.clamp(0.0, 1.0)).ceil() as usize).clamp(1, scores.len());
    order.truncate(keep);
    order
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lowest_fraction_keeps_at_least_one() {
        let s = [0.9, 0.1, 0.5, 0.05, f32::NAN];
        assert_eq!(lowest_fraction(&s, 0.4), vec![4, 3]);
        assert_eq!(lowest_fraction(&s, 0.0), vec![4]);
        assert_eq!(lowest_fraction(&s, 1.0).len(), 5);
        assert!(lowest_fraction(&[], 0.5).is_empty());
        // Ties by position.
        assert_eq!(lowest_fraction(&[0.2, 0.2, 0.2], 0.5), vec![0, 1]);
    }

    #[test]
    fn memory_counts() {
        let mut m = TrajectoryMemory::new();
        m.push(1, vec![vec![0.0], vec![1.0]]);
        m.push(2, Vec::new());
        m.push(3, vec![vec![2.0]]);
        assert_eq!((m.len(), m.state_count()), (2, 3));
        assert_eq!(m.trajectories()[1].iteration, 3);
    }
}
