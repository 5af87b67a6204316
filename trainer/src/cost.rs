//! The constraint cost `c(s)` that PPO-penalty subtracts from the reward: `r' = r − w_p · c(s')`.
//!
//! The cost is a parameter of training, not a global: experts use the environment's true
//! constraint ([`TrueCost`]), plain RL uses [`NoCost`], and constraint learning plugs in its learned
//! ζθ by implementing [`Cost`].

use crate::env::Environment;

/// A constraint cost over a batch of states.
pub trait Cost: Send + Sync {
    /// The cost of each state in `states`, a flat batch of full states (`n × env.state_dim()`):
    /// one value per state, 0 for feasible, positive (typically 1) for infeasible.
    ///
    /// PPO calls this on the state *reached* by each step, so the step that enters an infeasible
    /// state is the one penalised.
    fn cost(&self, env: &dyn Environment, states: &[f32]) -> Vec<f32>;
}

/// The environment's true constraint ([`Environment::true_cost`]), for training experts.
///
/// # Panics
/// When the environment does not know its true cost.
#[derive(Clone, Copy, Debug, Default)]
pub struct TrueCost;

impl Cost for TrueCost {
    fn cost(&self, env: &dyn Environment, states: &[f32]) -> Vec<f32> {
        states
            .chunks_exact(env.state_dim())
            .map(|s| {
                env.true_cost(s)
                    .expect("TrueCost needs an environment that knows its true cost")
            })
            .collect()
    }
}

/// No constraint: every state costs 0.
#[derive(Clone, Copy, Debug, Default)]
pub struct NoCost;

impl Cost for NoCost {
    fn cost(&self, env: &dyn Environment, states: &[f32]) -> Vec<f32> {
        vec![0.0; states.len() / env.state_dim()]
    }
}

impl<C: Cost + ?Sized> Cost for &C {
    fn cost(&self, env: &dyn Environment, states: &[f32]) -> Vec<f32> {
        (**self).cost(env, states)
    }
}
