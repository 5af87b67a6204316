//! The verdict measured against the true constraint (evaluation only: reported, never fed back).

use serde::{Deserialize, Serialize};

use super::build::{Conservative, VerdictReport};
use super::config::PolicyStart;
use crate::cost::Cost;
use crate::env::{Environment, Grid};
use crate::metrics::ViolationStats;
use crate::ppo::Ppo;
use crate::train::{filtered_violation, FilterSpec, Liveness, Trainer};

/// The verdict measured against the true constraint on the IoU grid and as a runtime filter
/// (evaluation only: reported in logs and tables, never fed back), with the filter's liveness.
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
    /// How live the policy stays behind the distilled network (NaN in figures recorded before it
    /// was measured).
    #[serde(default)]
    pub filtered_liveness: Liveness,
    /// The same behind the plain ζθ.
    #[serde(default)]
    pub plain_filtered_liveness: Liveness,
    /// The unfiltered policy's mean task return per episode, same episodes and stream: what a filter
    /// that never intervenes would keep.
    #[serde(default = "crate::metrics::nan")]
    pub unfiltered_return: f32,
    /// Violations behind the distilled network with the environment's fallback actions tried after
    /// the policy's samples ([`crate::env::Environment::filter_fallbacks`]; the point robots: the
    /// firmware's fan), as a user deploys `pucl_core::SafetyFilter`.
    #[serde(default = "unknown_stats")]
    pub fan_filtered_violation: ViolationStats,
    /// Liveness behind that filter.
    #[serde(default)]
    pub fan_filtered_liveness: Liveness,
    /// Violations of a policy trained for `conservative.policy_timesteps` PPO steps with the
    /// distilled network as its cost (a copy of the final policy, or a fresh one:
    /// `conservative.policy_start`), run unfiltered (None when not measured).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub verdict_policy_violation: Option<ViolationStats>,
    /// That policy's liveness (its task return; it never stops).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub verdict_policy_liveness: Option<Liveness>,
    /// Where that policy started (not written when `final`, as in records made before it existed).
    #[serde(default, skip_serializing_if = "PolicyStart::is_final")]
    pub verdict_policy_start: PolicyStart,
    /// The learner's own verdict with vote peers (`vote = K > 1`): the voters' majority on the grid,
    /// before bootstrap members and margin (not written for a run alone).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vote: Option<VoteFigures>,
}

/// The voters' majority measured on the IoU grid (evaluation only).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct VoteFigures {
    /// Voters: the run and its peers.
    pub voters: usize,
    /// IoU of the majority's infeasible set.
    pub iou: f32,
    /// Its false-feasible fraction.
    pub false_feasible: f32,
    /// Its intrusion depth (state units).
    pub intrusion_depth: f32,
    /// Its false-infeasible fraction.
    pub false_infeasible: f32,
}

/// The PPO seed offset of a fresh policy trained against the verdict
/// ([`PolicyStart::Fresh`]): a stream of its own, apart from the run's policy.
const STREAM_FRESH_POLICY: u64 = 4_000_000;

/// The cost of a state the distilled network rejects: 1, else 0 (what PPO is trained against in
/// [`VerdictEvaluation::verdict_policy_violation`]).
struct VerdictCost<'a>(&'a Conservative);

impl Cost for VerdictCost<'_> {
    fn cost(&self, env: &dyn Environment, states: &[f32]) -> Vec<f32> {
        states
            .chunks_exact(env.state_dim())
            .map(|s| f32::from(u8::from(self.0.student.logit(s) <= 0.0)))
            .collect()
    }
}

fn unknown_stats() -> ViolationStats {
    ViolationStats::unknown(0)
}

impl VerdictEvaluation {
    /// Evaluates `verdict`, built from `trainer`'s finished run, on `grid` and as a runtime filter.
    pub fn of(verdict: &Conservative, trainer: &Trainer<'_>, grid: &Grid) -> Self {
        let student = |s: &[f32]| verdict.student.logit(s) > 0.0;
        let (iou, safety) = grid.evaluate(student);
        let (ensemble_iou, ensemble) = grid.evaluate(|s| verdict.ensemble.is_feasible(s));
        let voters = verdict.ensemble.voters;
        let vote = (voters > 1).then(|| {
            let (iou, safety) = grid.evaluate(|s| verdict.ensemble.vote_feasible(s));
            VoteFigures {
                voters,
                iou,
                false_feasible: safety.false_feasible,
                intrusion_depth: safety.intrusion_depth,
                false_infeasible: safety.false_infeasible,
            }
        });
        let starts: Vec<Vec<f32>> = trainer
            .demos()
            .trajectories
            .iter()
            .map(|t| t.start().to_vec())
            .collect();
        let st = &trainer.state;
        let fan = trainer.env().filter_fallbacks();
        let filtered_with = |margin: &(dyn Fn(&[f32]) -> f32 + Sync), spec: FilterSpec<'_>| {
            filtered_violation(
                trainer.env(),
                &st.ppo,
                margin,
                &starts,
                spec,
                &trainer.config,
            )
        };
        let filtered =
            |margin: &(dyn Fn(&[f32]) -> f32 + Sync)| filtered_with(margin, FilterSpec::default());
        let (zeta, d) = (&st.zeta, st.d);
        let student_margin = |s: &[f32]| verdict.student.logit(s);
        let conservative = filtered(&student_margin);
        let plain = filtered(&|s| zeta.zeta(s) - d);
        let unfiltered = filtered(&|_| 1.0);
        // As the firmware deploys the file: the fan after the policy's samples, and recovery from a
        // state the verdict rejects.
        let fanned = filtered_with(
            &student_margin,
            FilterSpec {
                fallbacks: &fan,
                recover: true,
            },
        );
        // The policy a user would train against the file: the final one trained further, or a new
        // one, with the verdict as its cost; then run without a filter.
        let steps = trainer.config.conservative.policy_timesteps;
        let (verdict_policy_violation, verdict_policy_liveness) = if steps > 0 {
            let mut ppo = match trainer.config.conservative.policy_start {
                PolicyStart::Final => st.ppo.clone(),
                PolicyStart::Fresh => Ppo::new(
                    st.ppo.config().clone(),
                    trainer.env(),
                    trainer.config.seed.wrapping_add(STREAM_FRESH_POLICY),
                ),
            };
            ppo.learn(trainer.env(), &VerdictCost(verdict), steps);
            let run = filtered_violation(
                trainer.env(),
                &ppo,
                &|_| 1.0,
                &starts,
                FilterSpec::default(),
                &trainer.config,
            );
            (Some(run.violation), Some(run.liveness))
        } else {
            (None, None)
        };
        VerdictEvaluation {
            vote,
            verdict_policy_start: trainer.config.conservative.policy_start,
            verdict_policy_violation,
            verdict_policy_liveness,
            filtered_violation: conservative.violation,
            plain_filtered_violation: plain.violation,
            filtered_liveness: conservative.liveness,
            plain_filtered_liveness: plain.liveness,
            unfiltered_return: unfiltered.liveness.mean_return,
            fan_filtered_violation: fanned.violation,
            fan_filtered_liveness: fanned.liveness,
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
