//! The paper's loop: alternate a PPO-penalty policy update under the learned constraint with an
//! update of ζθ by the run's [constraint learner](crate::learners) (PU with memory replay by default).
//!
//! One iteration:
//! 1. PPO-penalty for `policy_timesteps` steps with `c_θ(s) = 1[ζθ(s) ≤ d]` (no cost before the first
//!    constraint update);
//! 2. sample `rollouts_per_start` trajectories from every demonstration's start state, as long as that
//!    demonstration (with `starts_per_demo = K > 1` also from its states at every `len/K`-th step, each
//!    as long as the rest of the demonstration and filtered against the demonstration's return from
//!    there: [`Demonstrations::sampling_starts`](crate::demos::Demonstrations::sampling_starts));
//! 3. the learner updates ζθ from the demonstrations and the samples. For PU: the
//!    [policy filter](crate::pu::policy_filter) keeps the samples with `r(τ) ≥ (1 + α)·r_demo` (the
//!    unlabeled data); ζθ is trained with BCE, demonstration states positive, unlabeled states plus the
//!    memory negative (skipped when no trajectory passed the filter);
//!    [`d = 0.5·f`](crate::pu::threshold); the [memory](crate::pu::memory) stores the lowest-ζ `1/N_m`
//!    of this iteration's infeasible states;
//! 4. evaluation (never fed back): IoU on the environment's grid, violation rate of the policy.
//!
//! The true constraint is used in step 4 only. Every iteration ends with a checkpoint from which
//! [`Trainer::resume`] continues bit-identically.
//!
//! This file holds the loop; [`log`] the per-iteration log, [`checkpoint`] the checkpoint files,
//! [`evaluate`](mod@evaluate) the evaluation against the true constraint, [`restart`] the rule that
//! starts a stuck policy afresh.

mod checkpoint;
mod evaluate;
mod log;
pub mod restart;

pub use checkpoint::CheckpointError;
pub use evaluate::{
    evaluate, filtered_violation, predicted_infeasible, Evaluation, FilterSpec, FilteredRun,
    Liveness,
};
pub use log::{log_csv, IterationLog};
pub use restart::PolicyRestart;

use std::time::Instant;

use rand_chacha::ChaCha8Rng;

use crate::backend;
use crate::config::TrainConfig;
use crate::cost::{Cost, NoCost};
use crate::demos::Demonstrations;
use crate::env::{Environment, Grid};
use crate::learners::{ConstraintLearner, LearnerState, UpdateInput};
use crate::ppo::Ppo;
use crate::pu::classifier::Normalisation;
use crate::pu::{Classifier, FloatMlp, LearnedCost};
use crate::rng;
use crate::trajectory::Trajectory;

/// Random sub-streams of one run's seed (evaluation has its own: [`evaluate`]).
const STREAM_PPO: u64 = 0;
const STREAM_LOOP: u64 = 1;
/// Seed offset of the policies a [`PolicyRestart`] starts (the n-th: this plus n).
const STREAM_RESTART: u64 = 6_000_000;

/// Errors of a training run; one line each.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// The demonstrations hold no trajectory.
    #[error("the demonstrations hold no trajectory")]
    NoDemonstrations,
    /// The demonstrations belong to another environment.
    #[error("demonstrations of '{demos}' cannot train '{env}'")]
    WrongEnvironment {
        /// The demonstrations' environment.
        demos: String,
        /// The run's environment.
        env: String,
    },
    /// A checkpoint cannot be written or read.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
}

/// Everything that evolves during a run; a checkpoint holds exactly this.
pub struct TrainState {
    /// The policy learner.
    pub ppo: Ppo,
    /// ζθ being trained.
    pub classifier: Classifier,
    /// The current float copy of ζθ.
    pub zeta: FloatMlp,
    /// Current label frequency.
    pub f: f32,
    /// Current threshold `d = 0.5·f`.
    pub d: f32,
    /// Whether ζθ has had at least one update (before that the policy trains without cost).
    pub trained: bool,
    /// What the constraint learner carries between iterations (the memory).
    pub learner: LearnerState,
    /// The loop's random stream (rollout noise, minibatch shuffles).
    pub rng: ChaCha8Rng,
    /// Index of the next iteration.
    pub iteration: usize,
    /// One row per finished iteration.
    pub log: Vec<IterationLog>,
    /// All states sampled from the policy in the last iteration (for plots and calibration).
    pub last_samples: Vec<Vec<f32>>,
    /// The negatives of the last constraint update that took gradient steps (the conservative
    /// verdict's members train on them; empty before the first such update and for MECL).
    pub last_negatives: Vec<Vec<f32>>,
}

/// A PU training run on one environment with one set of demonstrations.
pub struct Trainer<'e> {
    /// The configuration.
    pub config: TrainConfig,
    env: &'e dyn Environment,
    demos: Demonstrations,
    demo_states: Vec<Vec<f32>>,
    grid: Option<Grid>,
    learner: Box<dyn ConstraintLearner>,
    /// The evolving state.
    pub state: TrainState,
}

impl<'e> Trainer<'e> {
    /// A fresh run. Fails when the demonstrations are empty or do not belong to `env`.
    pub fn new(
        config: TrainConfig,
        env: &'e dyn Environment,
        demos: Demonstrations,
    ) -> Result<Self, TrainError> {
        let demo_states = check_demos(env, &demos)?;
        let mut init_rng = rng::stream(config.seed, STREAM_LOOP);
        let inputs = env.constraint_inputs().to_vec();
        let norm = Normalisation::fit(&demo_states, &inputs);
        let classifier = Classifier::new(
            config.classifier.clone(),
            inputs,
            norm,
            &backend::autodiff_device(),
            &mut init_rng,
        );
        let zeta = classifier.to_float();
        let learner = config.learner();
        let (f, d) = learner.threshold(&zeta, &demo_states);
        let ppo = Ppo::new(
            config.ppo.clone(),
            env,
            config.seed.wrapping_add(STREAM_PPO),
        );
        let state = TrainState {
            ppo,
            classifier,
            zeta,
            f,
            d,
            trained: false,
            learner: LearnerState::default(),
            rng: init_rng,
            iteration: 0,
            log: Vec::new(),
            last_samples: Vec::new(),
            last_negatives: Vec::new(),
        };
        Ok(Trainer {
            grid: env.grid(),
            config,
            env,
            demos,
            demo_states,
            learner,
            state,
        })
    }

    /// The environment.
    pub fn env(&self) -> &dyn Environment {
        self.env
    }

    /// The demonstrations.
    pub fn demos(&self) -> &Demonstrations {
        &self.demos
    }

    /// All demonstration states.
    pub fn demo_states(&self) -> &[Vec<f32>] {
        &self.demo_states
    }

    /// The IoU grid, if the environment has one.
    pub fn grid(&self) -> Option<&Grid> {
        self.grid.as_ref()
    }

    /// `true` when all configured iterations have run.
    pub fn finished(&self) -> bool {
        self.state.iteration >= self.config.iterations
    }

    /// Runs one iteration of the loop and returns its log row.
    pub fn step(&mut self) -> &IterationLog {
        let started = Instant::now();
        let cfg = &self.config;
        let st = &mut self.state;
        let k = st.iteration;

        // 1. Policy update under the current learned constraint.
        let learned = LearnedCost {
            zeta: st.zeta.clone(),
            d: st.d,
        };
        let cost: &dyn Cost = if st.trained { &learned } else { &NoCost };
        let mut budget = if k == 0 {
            cfg.initial_policy_timesteps.unwrap_or(cfg.policy_timesteps)
        } else {
            cfg.policy_timesteps
        };
        let mut restarts = st.log.last().map_or(0, |r| r.policy_restarts);
        if let Some(r) = cfg.policy_restart.as_ref().filter(|r| r.stuck(&st.log)) {
            st.ppo = Ppo::new(
                cfg.ppo.clone(),
                self.env,
                cfg.seed
                    .wrapping_add(STREAM_RESTART)
                    .wrapping_add(restarts as u64),
            );
            restarts += 1;
            budget = r.timesteps;
        }
        let ppo_stats = st.ppo.learn(self.env, cost, budget);

        // 2. Sample from the demonstrations' start states (and, with `starts_per_demo > 1`, from
        // states along them), each sample as long as the rest of its demonstration.
        let sampling = self.demos.sampling_starts(cfg.starts_per_demo);
        let demo_returns: Vec<f32> = sampling.iter().map(|s| s.reference_return).collect();
        let mut starts = Vec::new();
        let mut demo_of = Vec::new();
        for (i, s) in sampling.iter().enumerate() {
            for _ in 0..cfg.rollouts_per_start {
                starts.push(self.demos.trajectories[s.demo].states[s.from].clone());
                demo_of.push(i);
            }
        }
        let max_len = sampling.iter().map(|s| s.len).max().unwrap_or(0);
        let mut samples = st.ppo.rollout(
            self.env,
            &starts,
            max_len,
            cfg.deterministic_samples,
            &mut st.rng,
        );
        for (t, &i) in samples.iter_mut().zip(&demo_of) {
            truncate(t, sampling[i].len);
        }
        let returns: Vec<f32> = samples.iter().map(|t| t.episode_return).collect();
        // The cost the policy just trained against, on its samples (0 before the first update).
        let sampled: Vec<f32> = samples
            .iter()
            .flat_map(|t| t.states.iter().flatten().copied())
            .collect();
        let learned_cost = mean(&cost.cost(self.env, &sampled));

        // 3. Constraint update by the run's learner.
        let input = UpdateInput {
            iteration: k,
            demo_states: &self.demo_states,
            samples: &samples,
            demo_of: &demo_of,
            demo_returns: &demo_returns,
            constrained: st.trained,
        };
        let out = self.learner.update(
            &mut st.classifier,
            &st.zeta,
            &mut st.learner,
            &input,
            &mut st.rng,
        );
        st.trained |= out.stats.steps > 0;
        if out.stats.steps > 0 && !out.negatives.is_empty() {
            st.last_negatives = out.negatives;
        }
        st.zeta = out.zeta;
        st.f = out.f;
        st.d = out.d;
        let stats = out.stats;

        // 4. Evaluation against the true constraint (reported, never used for learning).
        let starts: Vec<Vec<f32>> = self
            .demos
            .trajectories
            .iter()
            .map(|t| t.start().to_vec())
            .collect();
        let ev = evaluate(
            self.env,
            self.grid.as_ref(),
            &st.ppo,
            &st.zeta,
            st.d,
            &starts,
            cfg,
            k,
        );

        st.log.push(IterationLog {
            iteration: k,
            // The run's steps (a restarted policy counts its own from zero).
            timesteps: st.log.last().map_or(0, |r| r.timesteps) + ppo_stats.timesteps,
            iou: ev.iou,
            violation_rate: ev.violation.rate,
            violation_ci_low: ev.violation.ci_low,
            violation_ci_high: ev.violation.ci_high,
            episodes_violating: ev.violation.episodes_violating,
            false_feasible: ev.safety.false_feasible,
            intrusion_depth: ev.safety.intrusion_depth,
            false_infeasible: ev.safety.false_infeasible,
            zeta_band: ev.zeta_band,
            max_abs_logit: ev.max_abs_logit,
            d: st.d,
            f: st.f,
            memory_size: st.learner.memory.len() + st.learner.trajectories.state_count(),
            sampled: samples.len(),
            passed: out.used_trajectories,
            unlabeled_states: out.negative_states,
            positive_loss: stats.positive_loss,
            negative_loss: stats.negative_loss,
            sample_return: mean(&returns),
            penalty_weight: ppo_stats.penalty_weight,
            policy_loss: ppo_stats.policy_loss,
            value_loss: ppo_stats.value_loss,
            seconds: started.elapsed().as_secs_f32(),
            learned_cost,
            policy_restarts: restarts,
        });
        st.last_samples = samples.into_iter().flat_map(|t| t.states).collect();
        st.iteration += 1;
        st.log.last().expect("just pushed")
    }
}

/// The demonstration states, after checking that the demonstrations fit `env`.
fn check_demos(env: &dyn Environment, demos: &Demonstrations) -> Result<Vec<Vec<f32>>, TrainError> {
    if demos.trajectories.is_empty() {
        return Err(TrainError::NoDemonstrations);
    }
    if demos.env != env.name() {
        return Err(TrainError::WrongEnvironment {
            demos: demos.env.clone(),
            env: env.name().into(),
        });
    }
    Ok(demos
        .trajectories
        .iter()
        .flat_map(|t| t.states.iter().cloned())
        .collect())
}

/// Cuts a trajectory to `len` steps, keeping its return consistent.
fn truncate(t: &mut Trajectory, len: usize) {
    if t.len() > len {
        t.final_state = t.states[len].clone();
        t.states.truncate(len);
        t.actions.truncate(len);
        t.rewards.truncate(len);
        t.episode_return = t.rewards.iter().sum();
    }
}

fn mean(v: &[f32]) -> f32 {
    if v.is_empty() {
        f32::NAN
    } else {
        v.iter().sum::<f32>() / v.len() as f32
    }
}
