//! The settings of the conservative verdict (`[conservative]` in a config) and their ranges.

use serde::{Deserialize, Serialize};

use crate::validate::{require, OutOfRange};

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
    /// Train the distilled network again (another `student_epochs` passes, at most `distil_rounds`
    /// rounds in all) while it agrees with the ensemble on fewer than this fraction of the uniform
    /// samples (0: one round). A student that has not learned the verdict errs both ways, and on
    /// its permissive side it walks through the members' agreement.
    #[serde(skip_serializing_if = "crate::skip::is_zero")]
    pub distil_agreement: f32,
    /// The most rounds of distillation (see `distil_agreement`).
    #[serde(skip_serializing_if = "crate::skip::is_one")]
    pub distil_rounds: usize,
    /// Extra distillation states along the ensemble's boundary, as a fraction of `distil_samples`
    /// (0: none): both states of nearby pairs the ensemble judges differently
    /// (`conservative/boundary.rs`). The student's threshold is still set on the uniform samples
    /// and the run's data only, so `distil_tolerance` keeps its meaning. Off by default: on
    /// Point-Circle (1.0, measured) the student follows the ensemble closely — seed 0 IoU 0.921 →
    /// 0.942, held-out demonstrations feasible 89.9 → 97.8 %, dev seed 100 better on every figure —
    /// but on seed 0 the ensemble's own wall lies 0.15 beyond the true one, and the student then
    /// does too (intrusion 0.05 → 0.15, filtered violation 0.69 → 8.2 %): the default student's
    /// approximation error erodes the boundary inward, and that erosion is part of its safety.
    /// (Not written when 0, so that configurations saved before it existed still match.)
    #[serde(skip_serializing_if = "crate::skip::is_zero")]
    pub distil_boundary: f32,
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
    /// Cells per classifier input into which the box is divided for the margin (1: one margin for
    /// the whole box). With more, each cell that holds enough held-out demonstration states
    /// (`conservative/calibrate.rs`) gets the largest margin that keeps `calibration` of *its* states
    /// feasible. One margin is set by the region where the members' boundary runs closest to the
    /// demonstrations; elsewhere — e.g. along a wall the demonstrations ride but no negative came near
    /// — the boundary can lie far beyond them, and a cell's own margin pulls it back to them.
    /// (Not written when 1, so that configurations saved before it existed still match.)
    #[serde(skip_serializing_if = "crate::skip::is_one")]
    pub margin_cells: usize,
    /// Hidden widths of the distilled network (default: the run's classifier's). The ensemble's
    /// agreement region is a more detailed shape than one member's boundary.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub student_hidden: Option<Vec<usize>>,
    /// Passes over the distillation samples (default: the run's classifier epochs).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub student_epochs: Option<usize>,
    /// Evaluation only (never changes the exported file): PPO steps for which a copy of the final
    /// policy is trained further with the exported verdict as its cost (`w_p` as in training), whose
    /// unfiltered violations are then reported beside the runtime filter's — the policy a user would
    /// train against the file instead of filtering. 0: not measured. (Not written when 0.)
    #[serde(skip_serializing_if = "crate::skip::is_zero")]
    pub policy_timesteps: usize,
    /// Where that policy starts: a copy of the run's final policy (`final`, the default) or a
    /// freshly initialised one (`fresh`: how ICRL papers evaluate a learned constraint, and what a
    /// user who trains a new policy against the file gets). Evaluation only. (Not written when
    /// `final`, so that configurations saved before it existed still match.)
    #[serde(skip_serializing_if = "PolicyStart::is_final")]
    pub policy_start: PolicyStart,
}

/// The start of the policy trained against the verdict ([`ConservativeConfig::policy_start`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PolicyStart {
    /// A copy of the run's final policy, trained on.
    #[default]
    Final,
    /// A new policy (the run's PPO settings, its own initialisation from the run's seed).
    Fresh,
}

impl PolicyStart {
    /// `self == Final` (for serde's `skip_serializing_if`).
    pub fn is_final(&self) -> bool {
        *self == PolicyStart::Final
    }

    /// What the policy trained against the verdict is, in words (`pucl train`'s output, results.md).
    pub fn description(self) -> &'static str {
        match self {
            PolicyStart::Final => "a copy of the final policy trained further",
            PolicyStart::Fresh => "a freshly initialised policy trained",
        }
    }
}

impl Default for ConservativeConfig {
    fn default() -> Self {
        ConservativeConfig {
            members: 8,
            calibration: 0.95,
            distil_samples: 20_000,
            distil_tolerance: 0.001,
            distil_boundary: 0.0,
            distil_agreement: 0.0,
            distil_rounds: 1,
            member_label_smoothing: 0.0,
            background: 0.0,
            margin_cells: 1,
            student_hidden: None,
            student_epochs: None,
            policy_timesteps: 0,
            policy_start: PolicyStart::Final,
        }
    }
}

impl ConservativeConfig {
    /// Checks the ranges.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        let m = self.members;
        require(
            m != 1 && m <= 1024,
            "conservative.members",
            "0 (off) or 2..=1024",
            m,
        )?;
        let c = self.calibration;
        require(
            c > 0.0 && c <= 1.0,
            "conservative.calibration",
            "in (0, 1]",
            c,
        )?;
        let t = self.distil_tolerance;
        require(
            (0.0..0.5).contains(&t),
            "conservative.distil_tolerance",
            "in [0, 0.5)",
            t,
        )?;
        let b = self.distil_boundary;
        require(
            (0.0..=10.0).contains(&b),
            "conservative.distil_boundary",
            "in [0, 10]",
            b,
        )?;
        let s = self.member_label_smoothing;
        let key = "conservative.member_label_smoothing";
        require((0.0..0.5).contains(&s), key, "in [0, 0.5)", s)?;
        let b = self.background;
        require(
            (0.0..=100.0).contains(&b),
            "conservative.background",
            "in [0, 100]",
            b,
        )?;
        let a = self.distil_agreement;
        require(
            (0.0..=1.0).contains(&a),
            "conservative.distil_agreement",
            "in [0, 1]",
            a,
        )?;
        let r = self.distil_rounds;
        require(
            (1..=100).contains(&r),
            "conservative.distil_rounds",
            "in 1..=100",
            r,
        )?;
        let k = self.margin_cells;
        require(
            (1..=32).contains(&k),
            "conservative.margin_cells",
            "in 1..=32",
            k,
        )?;
        let p = self.policy_timesteps;
        require(
            p <= 100_000_000,
            "conservative.policy_timesteps",
            "at most 100000000",
            p,
        )?;
        let n = self.distil_samples;
        require(
            m == 0 || n >= 1,
            "conservative.distil_samples",
            "at least 1",
            n,
        )
    }
}
