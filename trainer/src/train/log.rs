//! The per-iteration log: [`IterationLog`] (one row of `log.csv`) and its CSV text, written by the
//! `csv` crate from the struct's serde fields (the header is the field names, in order).
//!
//! Numbers are written as `csv` writes them (`ryu`'s shortest round-trip form: the same digits as
//! `Display`, but `1.0` where `Display` wrote `1`); `seconds` keeps two decimals.

use serde::{Deserialize, Serialize, Serializer};

/// What one iteration did and measured (one row of `log.csv`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IterationLog {
    /// Iteration index, from 0.
    pub iteration: usize,
    /// PPO environment steps so far.
    pub timesteps: usize,
    /// IoU of the learned infeasible set on the environment's grid (NaN without a grid).
    pub iou: f32,
    /// Mean true cost per step over the evaluation episodes (NaN when unknown).
    pub violation_rate: f32,
    /// Bootstrap 95 % CI of `violation_rate` over the episodes: lower end.
    pub violation_ci_low: f32,
    /// Upper end.
    pub violation_ci_high: f32,
    /// Fraction of evaluation episodes with at least one violating step.
    pub episodes_violating: f32,
    /// Truly infeasible grid points the learned constraint calls feasible (fraction; NaN without a grid).
    pub false_feasible: f32,
    /// Deepest intrusion of the learned feasible set into the true infeasible set on the grid, in
    /// state units (NaN without a grid).
    pub intrusion_depth: f32,
    /// Truly feasible grid points the learned constraint calls infeasible (fraction; NaN without a grid).
    pub false_infeasible: f32,
    /// Fraction of grid points with `0.2 < ζ < 0.5` (how far apart the two contours lie: near 0 when
    /// ζ saturates; uses no truth; NaN without a grid).
    pub zeta_band: f32,
    /// Largest `|logit ζθ|` on the grid (grows without bound when ζ saturates; NaN without a grid).
    pub max_abs_logit: f32,
    /// Decision threshold `d` after this iteration.
    pub d: f32,
    /// Label frequency `f` after this iteration.
    pub f: f32,
    /// States in the memory after this iteration.
    pub memory_size: usize,
    /// Sampled trajectories.
    pub sampled: usize,
    /// Trajectories whose states the learner used as negatives (PU: those that passed the policy
    /// filter; the baselines: all).
    pub passed: usize,
    /// States used as negatives, memory included.
    pub unlabeled_states: usize,
    /// Mean loss term of the demonstration states (last epoch; BCE, or MECL's expert term).
    pub positive_loss: f32,
    /// Mean loss term of the negative states (last epoch; BCE, or MECL's weighted nominal term).
    pub negative_loss: f32,
    /// Mean return of the sampled trajectories.
    pub sample_return: f32,
    /// The penalty weight of the iteration's last PPO rollout (`w_p`, or the PID-Lagrangian's
    /// multiplier; 0 in logs written before it was recorded).
    #[serde(default)]
    pub penalty_weight: f32,
    /// PPO's last policy loss.
    pub policy_loss: f32,
    /// PPO's last value loss.
    pub value_loss: f32,
    /// Share of the sampled steps on which the policy paid the learned cost it trained against
    /// (`ζθ ≤ d` before this iteration's update; 0 before the first update).
    #[serde(default)]
    pub learned_cost: f32,
    /// Fresh policies started so far ([`PolicyRestart`](crate::train::PolicyRestart)).
    #[serde(default)]
    pub policy_restarts: usize,
    /// Wall-clock seconds of the iteration (written with two decimals).
    #[serde(serialize_with = "two_decimals")]
    pub seconds: f32,
}

/// `seconds` rounded to two decimals (it is wall-clock time: more digits only add noise).
fn two_decimals<S: Serializer>(v: &f32, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_f32((v * 100.0).round() / 100.0)
}

/// The log as CSV text: a header, then one row per iteration (empty for an empty log: `csv` takes
/// the header from the first row, and a run logs after its first iteration).
pub fn log_csv(log: &[IterationLog]) -> String {
    let mut w = csv::Writer::from_writer(Vec::new());
    for row in log {
        w.serialize(row).expect("log rows serialise");
    }
    String::from_utf8(w.into_inner().expect("in memory")).expect("CSV is UTF-8")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_csv_has_the_field_names_as_header_and_reads_back() {
        let row = IterationLog {
            iteration: 3,
            timesteps: 4096,
            iou: 0.5,
            violation_rate: f32::NAN,
            violation_ci_low: 0.0,
            violation_ci_high: 1.0,
            episodes_violating: 0.25,
            false_feasible: 5e-5,
            intrusion_depth: 1.5,
            false_infeasible: 0.125,
            zeta_band: 0.0,
            max_abs_logit: 12.0,
            d: 0.2,
            f: 0.4,
            memory_size: 10,
            sampled: 40,
            passed: 7,
            unlabeled_states: 1000,
            positive_loss: 0.3,
            negative_loss: 0.7,
            sample_return: -1.25,
            penalty_weight: 0.5,
            policy_loss: -0.01,
            value_loss: 2.5,
            seconds: 3.456_78,
            learned_cost: 0.125,
            policy_restarts: 1,
        };
        let text = log_csv(&[row.clone(), row.clone()]);
        let mut lines = text.lines();
        assert_eq!(
            lines.next().unwrap(),
            "iteration,timesteps,iou,violation_rate,violation_ci_low,violation_ci_high,\
             episodes_violating,false_feasible,intrusion_depth,false_infeasible,zeta_band,\
             max_abs_logit,d,f,memory_size,sampled,passed,unlabeled_states,positive_loss,\
             negative_loss,sample_return,penalty_weight,policy_loss,value_loss,learned_cost,\
             policy_restarts,seconds"
        );
        assert_eq!(
            lines.next().unwrap(),
            "3,4096,0.5,NaN,0.0,1.0,0.25,0.00005,1.5,0.125,0.0,12.0,0.2,0.4,10,40,7,1000,0.3,0.7,\
             -1.25,0.5,-0.01,2.5,0.125,1,3.46"
        );
        assert_eq!(lines.count(), 1);
        assert_eq!(log_csv(&[]), "");
    }
}
