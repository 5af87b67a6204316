//! A trajectory: the states before each step, the actions taken, and the task rewards.

use crate::env::Environment;

/// One trajectory of an environment (a demonstration or a policy rollout).
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    /// The state before each step (`states[0]` is the start state). Two layouts on purpose: state
    /// *collections* (trajectories, demonstrations, memories, training sets — grown, subset, resampled
    /// and saved state by state) are `Vec<Vec<f32>>`; the per-step *batches* of the PPO hot path
    /// (`Environment::step_batch`, `Cost::cost`, `VecEnv`) are flat `n × dim` slices.
    pub states: Vec<Vec<f32>>,
    /// The action of each step, as given to the environment.
    pub actions: Vec<Vec<f32>>,
    /// The task reward of each step (no constraint penalty).
    pub rewards: Vec<f32>,
    /// The sum of `rewards`.
    pub episode_return: f32,
    /// The state after the last step.
    pub final_state: Vec<f32>,
}

impl Trajectory {
    /// Number of steps.
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    /// `true` when the trajectory has no steps.
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }

    /// The start state.
    pub fn start(&self) -> &[f32] {
        &self.states[0]
    }

    /// Runs `actions` from `start` in `env` (stopping early if the episode terminates).
    pub fn simulate(env: &dyn Environment, start: &[f32], actions: &[Vec<f32>]) -> Trajectory {
        let mut t = Trajectory {
            states: Vec::with_capacity(actions.len()),
            actions: Vec::with_capacity(actions.len()),
            rewards: Vec::with_capacity(actions.len()),
            episode_return: 0.0,
            final_state: start.to_vec(),
        };
        for a in actions {
            let r = env.step(&t.final_state, a);
            t.states.push(std::mem::replace(&mut t.final_state, r.next));
            t.actions.push(a.clone());
            t.rewards.push(r.reward);
            t.episode_return += r.reward;
            if r.done {
                break;
            }
        }
        t
    }

    /// A recorded trajectory (states and actions, e.g. from a CSV) with its rewards computed by
    /// re-simulating each recorded step: reward `t` is that of `env.step(states[t], actions[t])`.
    ///
    /// Stepping from each recorded state (rather than replaying the actions from the start) keeps
    /// rounding in the recorded numbers from accumulating. `final_state` is the simulated successor
    /// of the last recorded state.
    ///
    /// # Panics
    /// If `states` and `actions` have different lengths or are empty.
    pub fn from_recorded(
        env: &dyn Environment,
        states: Vec<Vec<f32>>,
        actions: Vec<Vec<f32>>,
    ) -> Trajectory {
        assert_eq!(states.len(), actions.len(), "one action per recorded state");
        assert!(!states.is_empty(), "a trajectory has at least one step");
        let mut rewards = Vec::with_capacity(states.len());
        let mut final_state = Vec::new();
        for (s, a) in states.iter().zip(&actions) {
            let r = env.step(s, a);
            rewards.push(r.reward);
            final_state = r.next;
        }
        let episode_return = rewards.iter().sum();
        Trajectory {
            states,
            actions,
            rewards,
            episode_return,
            final_state,
        }
    }

    /// Number of visited states (each state before a step, and the final state) that are truly
    /// infeasible, or `None` when the environment does not know its true cost.
    pub fn true_violations(&self, env: &dyn Environment) -> Option<usize> {
        let mut n = 0;
        for s in self.states.iter().chain(std::iter::once(&self.final_state)) {
            n += (env.true_cost(s)? >= 0.5) as usize;
        }
        Some(n)
    }

    /// The largest gap between a recorded next state and the simulated successor of the state
    /// before it (how well the recorded data agrees with the environment).
    pub fn max_replay_error(&self, env: &dyn Environment) -> f32 {
        let mut worst = 0.0f32;
        for t in 0..self.states.len().saturating_sub(1) {
            let r = env.step(&self.states[t], &self.actions[t]);
            for (a, b) in r.next.iter().zip(&self.states[t + 1]) {
                worst = worst.max((a - b).abs());
            }
        }
        worst
    }
}
