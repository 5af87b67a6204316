//! The penalty weight of PPO-penalty: fixed (the paper's `w_p`), or a PID-Lagrangian multiplier
//! that rises while the policy's cost rate exceeds a budget and falls back when it is under it
//! (Stooke, Achiam & Abbeel, "Responsive safety in reinforcement learning by PID Lagrangian
//! methods", ICML 2020; the authors' follow-up code trains its policies this way).
//!
//! The multiplier is updated after every rollout from that rollout's mean cost per step `J`:
//! with the error `e = J − budget`,
//! `I ← max(0, I + ki·e)`, `λ = clamp(I + kp·e + kd·max(0, J − J_prev), 0, max)`, and `I` starts at
//! `init` (so the first rollout is trained with `λ = init`). It applies to whatever cost PPO is given,
//! the learned one included: the budget is on the learned cost, never on the true constraint.

use serde::{Deserialize, Serialize};

/// `[ppo.lagrangian]`: the PID-Lagrangian's gains and budget.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidLagrangianConfig {
    /// The tolerated mean cost per step (0 … 1 for a 0/1 cost).
    pub budget: f32,
    /// Proportional gain.
    pub kp: f32,
    /// Integral gain (per rollout).
    pub ki: f32,
    /// Derivative gain (on rises of the cost rate only).
    #[serde(default)]
    pub kd: f32,
    /// The multiplier before the first rollout (the integral's start).
    pub init: f32,
    /// Upper limit of the multiplier.
    pub max: f32,
}

/// The PID-Lagrangian's state between rollouts (checkpointed with the agent).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PidLagrangian {
    /// The integral term `I`.
    pub integral: f32,
    /// The previous rollout's cost rate (`None` before the first).
    pub previous: Option<f32>,
    /// The multiplier for the next rollout.
    pub weight: f32,
}

impl PidLagrangian {
    /// The state before any rollout: `λ = init`.
    pub fn new(config: &PidLagrangianConfig) -> Self {
        PidLagrangian {
            integral: config.init.max(0.0),
            previous: None,
            weight: config.init.clamp(0.0, config.max),
        }
    }

    /// Takes one rollout's mean cost per step and returns the multiplier for the next one.
    pub fn update(&mut self, config: &PidLagrangianConfig, cost_rate: f32) -> f32 {
        let error = cost_rate - config.budget;
        self.integral = (self.integral + config.ki * error).max(0.0);
        let rise = self.previous.map_or(0.0, |p| (cost_rate - p).max(0.0));
        self.previous = Some(cost_rate);
        let w = self.integral + config.kp * error + config.kd * rise;
        self.weight = if w.is_finite() {
            w.clamp(0.0, config.max)
        } else {
            config.max
        };
        self.weight
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> PidLagrangianConfig {
        PidLagrangianConfig {
            budget: 0.01,
            kp: 1.0,
            ki: 0.1,
            kd: 0.0,
            init: 0.5,
            max: 10.0,
        }
    }

    #[test]
    fn starts_at_init_rises_over_budget_and_falls_back_under_it() {
        let c = config();
        let mut pid = PidLagrangian::new(&c);
        assert_eq!(pid.weight, 0.5);
        // Cost 0.21 per step: e = 0.2, I = 0.5 + 0.02, λ = I + 0.2.
        let w1 = pid.update(&c, 0.21);
        assert!((w1 - 0.72).abs() < 1e-6, "{w1}");
        let w2 = pid.update(&c, 0.21);
        assert!(w2 > w1);
        // Under budget the integral shrinks (never below 0) and so does λ.
        let mut last = w2;
        for _ in 0..1000 {
            let w = pid.update(&c, 0.0);
            assert!(w <= last && w >= 0.0);
            last = w;
        }
        assert_eq!(pid.integral, 0.0);
        assert_eq!(last, 0.0);
    }

    #[test]
    fn the_multiplier_is_clamped_and_the_derivative_acts_on_rises_only() {
        let c = PidLagrangianConfig {
            kd: 5.0,
            ..config()
        };
        let mut pid = PidLagrangian::new(&c);
        for _ in 0..1000 {
            pid.update(&c, 1.0);
        }
        assert_eq!(pid.weight, c.max);
        let mut a = PidLagrangian::new(&c);
        let mut b = PidLagrangian::new(&c);
        a.update(&c, 0.1);
        b.update(&c, 0.1);
        // A rise adds kd·(rise); a fall adds nothing beyond P and I.
        let up = a.update(&c, 0.3);
        let down = b.update(&c, 0.0);
        let i_up = 0.5 + 0.1 * 0.09 + 0.1 * 0.29;
        assert!((up - (i_up + 0.29 + 5.0 * 0.2)).abs() < 1e-5, "{up}");
        let i_down = 0.5 + 0.1 * 0.09 - 0.1 * 0.01;
        assert!((down - (i_down - 0.01)).abs() < 1e-5, "{down}");
        assert!(!pid.update(&c, f32::NAN).is_nan());
    }
}
