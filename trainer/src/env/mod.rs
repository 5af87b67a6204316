//! Environments: the [`Environment`] trait, batched stepping ([`VecEnv`]), the IoU [`Grid`] and the
//! built-in point-robot tasks (and, with the `mujoco` feature, the MuJoCo Ant-Wall).
//!
//! Environments are *stateless by design*: the state vector holds everything needed to simulate, so
//! one `&dyn Environment` can step any number of copies, from any state (demonstration start states,
//! grid points, resumed runs). The caller owns the states.

#[cfg(feature = "mujoco")]
pub mod ant;
mod grid;
#[cfg(feature = "mujoco")]
pub mod mujoco;
mod point;

#[cfg(feature = "mujoco")]
pub use ant::AntWall;
pub use grid::{Grid, GridAxis};
pub use point::{PointCircle, PointObstacle};

use rand::Rng;

/// The outcome of one step from a given state.
#[derive(Clone, Debug, PartialEq)]
pub struct StepResult {
    /// The state after the step.
    pub next: Vec<f32>,
    /// The task reward of the step (never the constraint penalty).
    pub reward: f32,
    /// `true` when the episode terminated (a true terminal state; running out of time is not this).
    pub done: bool,
}

/// A robot task that the trainer can learn in.
///
/// Implement this to plug in your own robot. The methods with defaults need no code for a simple
/// task whose policy sees the full state.
pub trait Environment: Send + Sync {
    /// Short, unique name (e.g. `"point-circle"`).
    fn name(&self) -> &str;
    /// Length of the state vector.
    fn state_dim(&self) -> usize;
    /// Length of the action vector.
    fn action_dim(&self) -> usize;
    /// Names of the state entries, in order (CSV column names).
    fn state_names(&self) -> Vec<String>;
    /// Names of the action entries, in order (CSV column names).
    fn action_names(&self) -> Vec<String>;
    /// Lowest value of each action entry; the policy's output is mapped onto `[low, high]`.
    fn action_low(&self) -> Vec<f32>;
    /// Highest value of each action entry.
    fn action_high(&self) -> Vec<f32>;
    /// Number of steps after which a training episode is cut off (truncated, not terminated).
    fn episode_len(&self) -> usize;
    /// Draws a start state.
    fn reset(&self, rng: &mut dyn Rng) -> Vec<f32>;
    /// One step from `state` with `action` (given in `[action_low, action_high]`; the environment
    /// applies its own clipping).
    fn step(&self, state: &[f32], action: &[f32]) -> StepResult;
    /// Actions a runtime safety filter tries, in order, when every action the policy proposed leads
    /// to a state the verdict calls infeasible, before it gives up and applies the zero action
    /// (default: none). The point robots give the firmware's candidate fan.
    fn filter_fallbacks(&self) -> Vec<Vec<f32>> {
        Vec::new()
    }
    /// Steps a flat batch of states (`n × state_dim`) with their actions (`n × action_dim`), in order.
    ///
    /// The default calls [`step`](Self::step) for each; an expensive environment may step the copies
    /// in parallel, but must return exactly what `step` returns for each copy (so that results do not
    /// depend on the number of threads).
    fn step_batch(&self, states: &[f32], actions: &[f32]) -> Vec<StepResult> {
        let (d, a) = (self.state_dim(), self.action_dim());
        states
            .chunks_exact(d)
            .zip(actions.chunks_exact(a))
            .map(|(s, u)| self.step(s, u))
            .collect()
    }
    /// The true constraint cost of a state (1 = infeasible, 0 = feasible), where it is known.
    ///
    /// For evaluation and for training experts only: constraint learning never sees it.
    fn true_cost(&self, _state: &[f32]) -> Option<f32> {
        None
    }
    /// Indices of the state entries that the constraint network sees.
    fn constraint_inputs(&self) -> &[usize];
    /// Length of the observation vector (what the policy sees).
    fn obs_dim(&self) -> usize {
        self.state_dim()
    }
    /// Appends the policy's observation of `state` to `out` (default: the state itself).
    fn observation(&self, state: &[f32], out: &mut Vec<f32>) {
        out.extend_from_slice(state);
    }
    /// The grid on which the IoU of a learned constraint is evaluated, where the task defines one.
    fn grid(&self) -> Option<Grid> {
        None
    }
}

/// Errors of environment lookup.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum EnvError {
    /// No built-in environment has this name.
    #[error("unknown environment '{0}' (known: {known})", known = NAMES.join(", "))]
    UnknownEnv(String),
    /// The environment exists but this build lacks the cargo feature it needs.
    #[error("{env} needs the `{feature}` feature (build with `--features {feature}`)")]
    NeedsFeature {
        /// The environment.
        env: String,
        /// The cargo feature of pucl-trainer.
        feature: String,
    },
    /// The environment could not be created (e.g. MuJoCo failed to load its model).
    #[error("cannot create environment '{env}': {message}")]
    Unavailable {
        /// The environment.
        env: String,
        /// Why.
        message: String,
    },
}

/// Which numbers a built-in environment uses where the paper text and the authors' code disagree.
///
/// One type for every place that names it: config files (`variant = "code"`), the command line
/// (`--variant paper`) and the environments.
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    serde::Serialize,
    serde::Deserialize,
    clap::ValueEnum,
)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    /// The authors' code (their demonstrations were recorded with it). The default.
    #[default]
    Code,
    /// The paper text (Point-Obstacle: wall at `x >= -1.5` and reward `-dist` without the `/20`;
    /// Ant-Wall: reward for the distance moved per step and a 27-D observation without x, y).
    Paper,
}

/// Every built-in environment's name (Ant-Wall needs the `mujoco` feature: without it [`by_name`]
/// says so).
pub const NAMES: &[&str] = &["point-circle", "point-obstacle", "ant-wall"];

/// Looks up a built-in environment: `"point-circle"`, `"point-obstacle"` or (with the `mujoco`
/// feature) `"ant-wall"`.
pub fn by_name(name: &str, variant: Variant) -> Result<Box<dyn Environment>, EnvError> {
    match name {
        "point-circle" => Ok(Box::new(PointCircle)),
        "point-obstacle" => Ok(Box::new(PointObstacle::new(variant))),
        #[cfg(feature = "mujoco")]
        "ant-wall" => AntWall::new()
            .map(|e| Box::new(e.with_variant(variant)) as Box<dyn Environment>)
            .map_err(|e| EnvError::Unavailable {
                env: name.into(),
                message: e.to_string(),
            }),
        #[cfg(not(feature = "mujoco"))]
        "ant-wall" => Err(EnvError::NeedsFeature {
            env: name.into(),
            feature: "mujoco".into(),
        }),
        other => Err(EnvError::UnknownEnv(other.to_string())),
    }
}

/// A finished episode, as reported by [`VecEnv::step`].
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeInfo {
    /// Sum of the task rewards (without any penalty).
    pub episode_return: f32,
    /// Number of steps.
    pub length: usize,
    /// Sum of the true costs of the visited states (after each step), if the environment knows them.
    pub true_cost: Option<f32>,
}

/// What [`VecEnv::step`] reports for the copies it stepped, in copy order.
#[derive(Clone, Debug, Default)]
pub struct VecStep {
    /// The state each copy reached (before any automatic reset): `n × state_dim`.
    pub next_states: Vec<f32>,
    /// Task rewards.
    pub rewards: Vec<f32>,
    /// The episode terminated (a terminal state; no bootstrapping).
    pub terminated: Vec<bool>,
    /// The episode was cut off at `episode_len` (bootstrap from `next_states`).
    pub truncated: Vec<bool>,
    /// Episodes that finished in this step.
    pub finished: Vec<EpisodeInfo>,
}

/// `n` copies of an environment stepped together, reset automatically when an episode ends.
#[derive(Clone, Debug, PartialEq)]
pub struct VecEnv {
    n: usize,
    state_dim: usize,
    states: Vec<f32>,
    steps: Vec<usize>,
    returns: Vec<f32>,
    costs: Vec<Option<f32>>,
}

/// The plain data of a [`VecEnv`], for checkpoints.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VecEnvState {
    /// Current states, `n × state_dim`.
    pub states: Vec<f32>,
    /// Steps taken in the current episode of each copy.
    pub steps: Vec<usize>,
    /// Task return so far of each copy.
    pub returns: Vec<f32>,
    /// True cost so far of each copy.
    pub costs: Vec<Option<f32>>,
}

impl VecEnv {
    /// `n` copies, each reset from `rng` in copy order.
    pub fn new(env: &dyn Environment, n: usize, rng: &mut dyn Rng) -> Self {
        let states = (0..n).flat_map(|_| env.reset(rng)).collect();
        VecEnv {
            n,
            state_dim: env.state_dim(),
            states,
            steps: vec![0; n],
            returns: vec![0.0; n],
            costs: vec![Some(0.0); n],
        }
    }

    /// Number of copies.
    pub fn len(&self) -> usize {
        self.n
    }

    /// `true` when there are no copies.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The current states, `n × state_dim`.
    pub fn states(&self) -> &[f32] {
        &self.states
    }

    /// The current state of copy `i`.
    pub fn state(&self, i: usize) -> &[f32] {
        &self.states[i * self.state_dim..(i + 1) * self.state_dim]
    }

    /// Steps every copy with its action (`actions` is `n × action_dim`). Copies whose episode ended
    /// are reset from `rng` (in copy order); `out.next_states` holds the states reached before that.
    pub fn step(
        &mut self,
        env: &dyn Environment,
        actions: &[f32],
        rng: &mut dyn Rng,
        out: &mut VecStep,
    ) {
        let (d, a) = (self.state_dim, env.action_dim());
        assert_eq!(actions.len(), self.n * a, "one action per copy");
        out.next_states.clear();
        out.rewards.clear();
        out.terminated.clear();
        out.truncated.clear();
        out.finished.clear();
        let results = env.step_batch(&self.states, actions);
        for (i, r) in results.into_iter().enumerate() {
            self.steps[i] += 1;
            self.returns[i] += r.reward;
            self.costs[i] = match (self.costs[i], env.true_cost(&r.next)) {
                (Some(sum), Some(c)) => Some(sum + c),
                _ => None,
            };
            let truncated = !r.done && self.steps[i] >= env.episode_len();
            out.next_states.extend_from_slice(&r.next);
            out.rewards.push(r.reward);
            out.terminated.push(r.done);
            out.truncated.push(truncated);
            if r.done || truncated {
                out.finished.push(EpisodeInfo {
                    episode_return: self.returns[i],
                    length: self.steps[i],
                    true_cost: self.costs[i],
                });
                let start = env.reset(rng);
                self.states[i * d..(i + 1) * d].copy_from_slice(&start);
                self.steps[i] = 0;
                self.returns[i] = 0.0;
                self.costs[i] = Some(0.0);
            } else {
                self.states[i * d..(i + 1) * d].copy_from_slice(&r.next);
            }
        }
    }

    /// The plain data of this batch, for checkpoints.
    pub fn to_state(&self) -> VecEnvState {
        VecEnvState {
            states: self.states.clone(),
            steps: self.steps.clone(),
            returns: self.returns.clone(),
            costs: self.costs.clone(),
        }
    }

    /// Rebuilds a batch from [`VecEnv::to_state`]'s data.
    pub fn from_state(env: &dyn Environment, s: VecEnvState) -> Self {
        VecEnv {
            n: s.steps.len(),
            state_dim: env.state_dim(),
            states: s.states,
            steps: s.steps,
            returns: s.returns,
            costs: s.costs,
        }
    }
}
