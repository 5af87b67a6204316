//! The paper's loop: alternate a PPO-penalty policy update under the learned constraint with an
//! update of ζθ by the run's [constraint learner](crate::learners) (PU with memory replay by default).
//!
//! One iteration:
//! 1. PPO-penalty for `policy_timesteps` steps with `c_θ(s) = 1[ζθ(s) ≤ d]` (no cost before the first
//!    constraint update);
//! 2. sample `rollouts_per_start` trajectories from every demonstration's start state, as long as that
//!    demonstration;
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

use std::fs;
use std::path::Path;
use std::time::Instant;

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::atomic::write_atomic;
use crate::backend;
use crate::config::TrainConfig;
use crate::cost::{Cost, NoCost};
use crate::demos::Demonstrations;
use crate::env::{Environment, Grid};
use crate::learners::{ConstraintLearner, LearnerState, UpdateInput};
use crate::metrics;
use crate::ppo::Ppo;
use crate::pu::classifier::sigmoid;
use crate::pu::classifier::Normalisation;
use crate::pu::trajectory_memory::TrajectoryMemory;
use crate::pu::{threshold, Classifier, FloatMlp, LearnedCost, Memory};
use crate::rng::{self, RngState};
use crate::trajectory::Trajectory;

/// Random sub-streams of one run's seed.
const STREAM_PPO: u64 = 0;
const STREAM_LOOP: u64 = 1;
const STREAM_EVAL_BASE: u64 = 1_000;
const STREAM_FILTERED_EVAL: u64 = 900;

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
    /// PPO's last policy loss.
    pub policy_loss: f32,
    /// PPO's last value loss.
    pub value_loss: f32,
    /// Wall-clock seconds of the iteration.
    pub seconds: f32,
}

impl IterationLog {
    /// The CSV header of [`IterationLog::csv_row`].
    pub const CSV_HEADER: &'static str = "iteration,timesteps,iou,violation_rate,violation_ci_low,violation_ci_high,episodes_violating,false_feasible,intrusion_depth,false_infeasible,zeta_band,max_abs_logit,d,f,memory_size,sampled,passed,unlabeled_states,positive_loss,negative_loss,sample_return,policy_loss,value_loss,seconds";

    /// One CSV row.
    pub fn csv_row(&self) -> String {
        format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{:.2}",
            self.iteration,
            self.timesteps,
            self.iou,
            self.violation_rate,
            self.violation_ci_low,
            self.violation_ci_high,
            self.episodes_violating,
            self.false_feasible,
            self.intrusion_depth,
            self.false_infeasible,
            self.zeta_band,
            self.max_abs_logit,
            self.d,
            self.f,
            self.memory_size,
            self.sampled,
            self.passed,
            self.unlabeled_states,
            self.positive_loss,
            self.negative_loss,
            self.sample_return,
            self.policy_loss,
            self.value_loss,
            self.seconds
        )
    }
}

/// The log as CSV text.
pub fn log_csv(log: &[IterationLog]) -> String {
    let mut s = String::from(IterationLog::CSV_HEADER);
    s.push('\n');
    for row in log {
        s.push_str(&row.csv_row());
        s.push('\n');
    }
    s
}

/// Errors of a training run.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// The configuration does not fit the environment or the demonstrations.
    #[error("{0}")]
    Invalid(String),
    /// A checkpoint cannot be written or read.
    #[error("checkpoint: {0}")]
    Checkpoint(String),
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
        let learner = config.method.learner(&config);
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
        let budget = if k == 0 {
            cfg.initial_policy_timesteps.unwrap_or(cfg.policy_timesteps)
        } else {
            cfg.policy_timesteps
        };
        let ppo_stats = st.ppo.learn(self.env, cost, budget);

        // 2. Sample from the demonstrations' start states.
        let demo_returns = self.demos.returns();
        let mut starts = Vec::new();
        let mut demo_of = Vec::new();
        for (i, t) in self.demos.trajectories.iter().enumerate() {
            for _ in 0..cfg.rollouts_per_start {
                starts.push(t.start().to_vec());
                demo_of.push(i);
            }
        }
        let max_len = self
            .demos
            .trajectories
            .iter()
            .map(Trajectory::len)
            .max()
            .unwrap_or(0);
        let mut samples = st.ppo.rollout(
            self.env,
            &starts,
            max_len,
            cfg.deterministic_samples,
            &mut st.rng,
        );
        for (t, &i) in samples.iter_mut().zip(&demo_of) {
            truncate(t, self.demos.trajectories[i].len());
        }
        let returns: Vec<f32> = samples.iter().map(|t| t.episode_return).collect();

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
            timesteps: st.ppo.total_timesteps(),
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
            policy_loss: ppo_stats.policy_loss,
            value_loss: ppo_stats.value_loss,
            seconds: started.elapsed().as_secs_f32(),
        });
        st.last_samples = samples.into_iter().flat_map(|t| t.states).collect();
        st.iteration += 1;
        st.log.last().expect("just pushed")
    }

    /// Writes a checkpoint of the current state into `dir/checkpoint/` (atomically: a new
    /// `ckpt-NNNN` directory, then the `latest` pointer, then the previous one is removed).
    pub fn save_checkpoint(&self, dir: &Path) -> Result<(), TrainError> {
        let err = |e: String| TrainError::Checkpoint(e);
        let root = dir.join("checkpoint");
        let name = format!("ckpt-{:04}", self.state.iteration);
        let ck = root.join(&name);
        if ck.exists() {
            fs::remove_dir_all(&ck).map_err(|e| err(format!("{}: {e}", ck.display())))?;
        }
        fs::create_dir_all(&ck).map_err(|e| err(format!("{}: {e}", ck.display())))?;
        self.state.ppo.save(&ck).map_err(|e| err(e.to_string()))?;
        let st = &self.state;
        let saved = SavedState {
            version: CHECKPOINT_VERSION,
            config: self.config.clone(),
            zeta: st.zeta.clone(),
            f: st.f,
            d: st.d,
            trained: st.trained,
            memory: st.learner.memory.clone(),
            trajectories: st.learner.trajectories.clone(),
            rng: RngState::of(&st.rng),
            iteration: st.iteration,
            log: st.log.clone(),
            last_samples: st.last_samples.clone(),
            last_negatives: st.last_negatives.clone(),
        };
        let json = serde_json::to_vec(&saved).map_err(|e| err(e.to_string()))?;
        write_atomic(&ck.join("state.json"), &json).map_err(|e| err(e.to_string()))?;
        let optim = st.classifier.optimiser_bytes().map_err(err)?;
        write_atomic(&ck.join("classifier-optim.bin"), &optim).map_err(|e| err(e.to_string()))?;
        write_atomic(&root.join("latest"), name.as_bytes()).map_err(|e| err(e.to_string()))?;
        // Older checkpoints are no longer needed.
        if let Ok(entries) = fs::read_dir(&root) {
            for e in entries.flatten() {
                let n = e.file_name().to_string_lossy().into_owned();
                if n.starts_with("ckpt-") && n != name {
                    let _ = fs::remove_dir_all(e.path());
                }
            }
        }
        Ok(())
    }

    /// Continues a run from the last checkpoint in `dir/checkpoint/`. The configuration is the one
    /// saved in the checkpoint; `demos` must be the run's demonstrations.
    pub fn resume(
        dir: &Path,
        env: &'e dyn Environment,
        demos: Demonstrations,
    ) -> Result<Self, TrainError> {
        let err = |e: String| TrainError::Checkpoint(e);
        let root = dir.join("checkpoint");
        let latest = fs::read_to_string(root.join("latest"))
            .map_err(|e| err(format!("no checkpoint in '{}': {e}", dir.display())))?;
        let ck = root.join(latest.trim());
        let json =
            fs::read(ck.join("state.json")).map_err(|e| err(format!("{}: {e}", ck.display())))?;
        let mut value: serde_json::Value =
            serde_json::from_slice(&json).map_err(|e| err(format!("{}: {e}", ck.display())))?;
        upgrade_saved_config(&mut value);
        let saved: SavedState =
            serde_json::from_value(value).map_err(|e| err(format!("{}: {e}", ck.display())))?;
        if saved.version != CHECKPOINT_VERSION {
            return Err(err(format!(
                "{}: version {} (expected {CHECKPOINT_VERSION})",
                ck.display(),
                saved.version
            )));
        }
        if saved.config.env != env.name() {
            return Err(err(format!(
                "{}: written for '{}', not '{}'",
                ck.display(),
                saved.config.env,
                env.name()
            )));
        }
        let demo_states = check_demos(env, &demos)?;
        let ppo = Ppo::load(&ck, env).map_err(|e| err(e.to_string()))?;
        let mut classifier = Classifier::from_float(
            saved.config.classifier.clone(),
            &saved.zeta,
            &backend::autodiff_device(),
        );
        let optim = fs::read(ck.join("classifier-optim.bin"))
            .map_err(|e| err(format!("{}: {e}", ck.display())))?;
        classifier.load_optimiser_bytes(optim).map_err(err)?;
        let state = TrainState {
            ppo,
            classifier,
            zeta: saved.zeta,
            f: saved.f,
            d: saved.d,
            trained: saved.trained,
            learner: LearnerState {
                memory: saved.memory,
                trajectories: saved.trajectories,
            },
            rng: saved.rng.restore(),
            iteration: saved.iteration,
            log: saved.log,
            last_samples: saved.last_samples,
            last_negatives: saved.last_negatives,
        };
        let learner = saved.config.method.learner(&saved.config);
        Ok(Trainer {
            grid: env.grid(),
            config: saved.config,
            env,
            demos,
            demo_states,
            learner,
            state,
        })
    }
}

const CHECKPOINT_VERSION: u32 = 1;

#[derive(Serialize, Deserialize)]
struct SavedState {
    version: u32,
    config: TrainConfig,
    zeta: FloatMlp,
    f: f32,
    d: f32,
    trained: bool,
    /// The learner's state (its memory; the only state any learner keeps).
    memory: Memory,
    /// The trajectory memory of `pucl` (absent in checkpoints written before it existed).
    #[serde(default)]
    trajectories: TrajectoryMemory,
    rng: RngState,
    iteration: usize,
    log: Vec<IterationLog>,
    last_samples: Vec<Vec<f32>>,
    /// The last training update's negatives (absent in checkpoints written before the conservative
    /// verdict existed: a resumed finished run then exports the plain model).
    #[serde(default)]
    last_negatives: Vec<Vec<f32>>,
}

/// Checkpoints written before the constraint learners existed carry `pu.memory` instead of `method`.
fn upgrade_saved_config(saved: &mut serde_json::Value) {
    let Some(config) = saved.get_mut("config").and_then(|c| c.as_object_mut()) else {
        return;
    };
    let memory = config
        .get_mut("pu")
        .and_then(|p| p.as_object_mut())
        .and_then(|p| p.remove("memory"));
    if !config.contains_key("method") {
        let method = if memory.and_then(|m| m.as_bool()) == Some(false) {
            "pu-no-memory"
        } else {
            "pu"
        };
        config.insert("method".into(), serde_json::Value::String(method.into()));
    }
}

/// The demonstration states, after checking that the demonstrations fit `env`.
fn check_demos(env: &dyn Environment, demos: &Demonstrations) -> Result<Vec<Vec<f32>>, TrainError> {
    if demos.trajectories.is_empty() {
        return Err(TrainError::Invalid(
            "the demonstrations hold no trajectory".into(),
        ));
    }
    if demos.env != env.name() {
        return Err(TrainError::Invalid(format!(
            "demonstrations of '{}' cannot train '{}'",
            demos.env,
            env.name()
        )));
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

/// The states where `ζθ ≤ d` on a grid, in the grid's order.
pub fn predicted_infeasible(grid: &Grid, zeta: &FloatMlp, d: f32) -> Vec<bool> {
    (0..grid.len())
        .map(|i| threshold::is_infeasible(zeta.zeta(&grid.point(i)), d))
        .collect()
}

/// What [`evaluate`] measured.
#[derive(Clone, Copy, Debug)]
pub struct Evaluation {
    /// IoU on the grid (NaN without one).
    pub iou: f32,
    /// False-feasible and false-infeasible fractions and intrusion depth (NaN without a grid).
    pub safety: metrics::GridSafety,
    /// Violation rate with its CI (NaN when the true cost is unknown).
    pub violation: metrics::ViolationStats,
    /// Fraction of grid points with `0.2 < ζ < 0.5`.
    pub zeta_band: f32,
    /// Largest `|logit|` on the grid.
    pub max_abs_logit: f32,
}

/// Bootstrap resamples of the violation CI.
const BOOTSTRAP_RESAMPLES: usize = 1000;

/// Evaluation against the true constraint (reported, never fed back): IoU and safety figures of the
/// learned constraint on the grid, and the policy's violations over `eval_episodes` stochastic
/// episodes of the environment's episode length from the demonstrations' start states, taken in turn
/// (an evaluation stream of its own per iteration, so evaluating never shifts training).
#[allow(clippy::too_many_arguments)]
pub fn evaluate(
    env: &dyn Environment,
    grid: Option<&Grid>,
    ppo: &Ppo,
    zeta: &FloatMlp,
    d: f32,
    demo_starts: &[Vec<f32>],
    cfg: &TrainConfig,
    iteration: usize,
) -> Evaluation {
    // One pass over the grid: the logits give the verdicts (ζ = σ(logit)) and the ζ band.
    let (iou, safety, zeta_band, max_abs_logit) = match grid {
        None => {
            let nan = metrics::GridSafety {
                false_feasible: f32::NAN,
                false_infeasible: f32::NAN,
                intrusion_depth: f32::NAN,
            };
            (f32::NAN, nan, f32::NAN, f32::NAN)
        }
        Some(g) => {
            let logits: Vec<f32> = (0..g.len()).map(|i| zeta.logit(&g.point(i))).collect();
            let pred: Vec<bool> = logits
                .iter()
                .map(|&l| threshold::is_infeasible(sigmoid(l), d))
                .collect();
            let band = logits
                .iter()
                .filter(|&&l| (0.2..0.5).contains(&sigmoid(l)) && sigmoid(l) > 0.2)
                .count();
            let max_abs = logits.iter().fold(0.0f32, |m, l| m.max(l.abs()));
            (
                g.iou(&pred),
                g.safety(&pred),
                band as f32 / logits.len().max(1) as f32,
                max_abs,
            )
        }
    };
    let mut eval_rng = rng::stream(cfg.seed, STREAM_EVAL_BASE + iteration as u64);
    let starts: Vec<Vec<f32>> = if demo_starts.is_empty() {
        (0..cfg.eval_episodes)
            .map(|_| env.reset(&mut eval_rng))
            .collect()
    } else {
        (0..cfg.eval_episodes)
            .map(|i| demo_starts[i % demo_starts.len()].clone())
            .collect()
    };
    let episodes = ppo.rollout(env, &starts, env.episode_len(), false, &mut eval_rng);
    // The true cost of every state reached (after each step), per episode.
    let costs: Option<Vec<Vec<f32>>> = episodes
        .iter()
        .map(|t| {
            t.states
                .iter()
                .skip(1)
                .chain(std::iter::once(&t.final_state))
                .map(|s| env.true_cost(s))
                .collect()
        })
        .collect();
    let violation = costs.map_or(
        metrics::ViolationStats {
            rate: f32::NAN,
            ci_low: f32::NAN,
            ci_high: f32::NAN,
            episodes_violating: f32::NAN,
            episodes: episodes.len(),
        },
        |c| metrics::violation_stats(&c, BOOTSTRAP_RESAMPLES),
    );
    Evaluation {
        iou,
        safety,
        violation,
        zeta_band,
        max_abs_logit,
    }
}

/// Alternative policy samples tried by [`filtered_violation`] before it stops the robot.
const FILTER_CANDIDATES: usize = 8;

/// The violation rate of the policy run behind a runtime safety filter over `is_feasible` (as a user
/// deploys a verdict), over `cfg.eval_episodes` stochastic episodes of the environment's length from the
/// demonstrations' start states in turn: each step the policy's sampled action is kept if the verdict
/// calls the predicted next state feasible, else up to [`FILTER_CANDIDATES`] further samples of the
/// policy are tried, else the robot takes the zero action (for the point robots: stop). The true cost
/// is evaluation only; its own random stream, so it never shifts training.
pub fn filtered_violation(
    env: &dyn Environment,
    ppo: &Ppo,
    is_feasible: &(dyn Fn(&[f32]) -> bool + Sync),
    demo_starts: &[Vec<f32>],
    cfg: &TrainConfig,
) -> metrics::ViolationStats {
    let mut rng = rng::stream(cfg.seed, STREAM_FILTERED_EVAL);
    let n = cfg.eval_episodes;
    let mut states: Vec<Vec<f32>> = (0..n)
        .map(|i| {
            demo_starts
                .get(i % demo_starts.len().max(1))
                .cloned()
                .unwrap_or_else(|| env.reset(&mut rng))
        })
        .collect();
    let a_dim = env.action_dim();
    let mut costs: Vec<Vec<f32>> = vec![Vec::new(); n];
    let mut live: Vec<bool> = vec![true; n];
    let mut unknown = false;
    for _ in 0..env.episode_len() {
        let idx: Vec<usize> = (0..n).filter(|&i| live[i]).collect();
        if idx.is_empty() {
            break;
        }
        let flat: Vec<f32> = idx.iter().flat_map(|&i| states[i].clone()).collect();
        let proposed = ppo.act(env, &flat, false, &mut rng);
        for (k, &i) in idx.iter().enumerate() {
            let s = &states[i];
            let mut chosen = env.step(s, &proposed[k * a_dim..(k + 1) * a_dim]);
            if !is_feasible(&chosen.next) {
                let repeated: Vec<f32> = (0..FILTER_CANDIDATES).flat_map(|_| s.clone()).collect();
                let others = ppo.act(env, &repeated, false, &mut rng);
                chosen = others
                    .chunks(a_dim)
                    .map(|a| env.step(s, a))
                    .find(|r| is_feasible(&r.next))
                    .unwrap_or_else(|| env.step(s, &vec![0.0; a_dim]));
            }
            match env.true_cost(&chosen.next) {
                Some(c) => costs[i].push(c),
                None => unknown = true,
            }
            live[i] = !chosen.done;
            states[i] = chosen.next;
        }
    }
    if unknown {
        return metrics::ViolationStats {
            rate: f32::NAN,
            ci_low: f32::NAN,
            ci_high: f32::NAN,
            episodes_violating: f32::NAN,
            episodes: n,
        };
    }
    metrics::violation_stats(&costs, BOOTSTRAP_RESAMPLES)
}
