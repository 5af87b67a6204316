//! Experts: PPO-penalty trained with the environment's true constraint (entropy-regularised), then
//! demonstrations recorded from seeded start states.
//!
//! One seed drives everything: the agent (weights, training) uses it directly, the demonstration
//! start states a separate ChaCha8 stream of the same seed.

use std::path::Path;

use pucl_core::robot::obstacle;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::{builtin_expert_text, parse_toml, read_text, ConfigError};
use crate::cost::TrueCost;
use crate::demos::Demonstrations;
use crate::env::{Environment, Variant};
use crate::ppo::{Ppo, PpoConfig, PpoStats};
use crate::trajectory::Trajectory;
use crate::validate::require;

/// How an expert is trained and how its demonstrations are recorded: `trainer/configs/experts/<env>.toml`
/// (built in), or a file given to `pucl expert --config`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExpertConfig {
    /// Environment name.
    pub env: String,
    /// Which numbers the environment uses where paper and code differ.
    #[serde(default)]
    pub variant: Variant,
    /// PPO hyperparameters (the penalty weight applies to the true cost).
    #[serde(default)]
    pub ppo: PpoConfig,
    /// Training budget in environment steps.
    pub timesteps: usize,
    /// Number of demonstrations to record.
    pub demos: usize,
    /// Steps per demonstration.
    pub demo_len: usize,
    /// Record the policy's mean action (`true`) or samples.
    pub deterministic: bool,
    /// Start states drawn at most, in total; trajectories that visit a truly infeasible state are
    /// rejected and another start is drawn.
    pub max_starts: usize,
    /// Experts trained (seeds `seed`, `seed + 1`, …); the demonstrations are recorded by the one
    /// whose demonstrations (same start states for all) earn the highest mean return.
    pub members: usize,
    /// Point-Circle: the mean demonstration return below which the demonstrations are refused (exit
    /// 1 after writing them); `None`, not written: 12 per 150 steps.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_mean_return: Option<f32>,
}

impl ExpertConfig {
    /// The built-in expert configuration of an environment (`trainer/configs/experts/<env>.toml`)
    /// with `key=value` overrides.
    pub fn builtin(env: &str, overrides: &[String]) -> Result<Self, ConfigError> {
        Self::parse(
            builtin_expert_text(env)?,
            &format!("(built-in expert {env})"),
            overrides,
        )
    }

    /// An expert configuration file with `key=value` overrides.
    pub fn read(path: &Path, overrides: &[String]) -> Result<Self, ConfigError> {
        let text = read_text(path)?;
        Self::parse(&text, &format!("'{}'", path.display()), overrides)
    }

    /// Parses expert configuration TOML and applies overrides.
    pub fn parse(text: &str, source_name: &str, overrides: &[String]) -> Result<Self, ConfigError> {
        let c: ExpertConfig = parse_toml(text, source_name, overrides, |_| {})?;
        let out_of_range = |source| ConfigError::OutOfRange {
            source_name: source_name.to_string(),
            source,
        };
        require(c.demos >= 1, "demos", "at least 1", c.demos).map_err(out_of_range)?;
        require(c.demo_len >= 1, "demo_len", "at least 1", c.demo_len).map_err(out_of_range)?;
        Ok(c)
    }
}

/// The outcome of [`run`].
#[derive(Debug)]
pub struct ExpertReport {
    /// The trained agent.
    pub agent: Ppo,
    /// Statistics of the last training call.
    pub training: PpoStats,
    /// The accepted demonstrations.
    pub demos: Demonstrations,
    /// Trajectories rejected because they visited a truly infeasible state.
    pub rejected: usize,
    /// Which member recorded the demonstrations (its seed is `seed + member`).
    pub member: usize,
}

/// Trains an expert on `env` with the true constraint as the penalty.
pub fn train(env: &dyn Environment, config: &ExpertConfig, seed: u64) -> (Ppo, PpoStats) {
    train_with_progress(env, config, seed, &mut |_| {})
}

/// [`train`], calling `progress` after every 50 PPO iterations (the result does not depend on it).
pub fn train_with_progress(
    env: &dyn Environment,
    config: &ExpertConfig,
    seed: u64,
    progress: &mut dyn FnMut(&PpoStats),
) -> (Ppo, PpoStats) {
    let mut agent = Ppo::new(config.ppo.clone(), env, seed);
    let chunk = 50 * config.ppo.n_envs * config.ppo.n_steps;
    let mut stats = PpoStats::default();
    while agent.total_timesteps() < config.timesteps {
        let left = config.timesteps - agent.total_timesteps();
        stats = agent.learn(env, &TrueCost, left.min(chunk));
        progress(&stats);
    }
    (agent, stats)
}

/// Records `config.demos` demonstrations of `agent` from start states drawn from `seed`'s second
/// stream, rejecting trajectories that visit a truly infeasible state. Returns the demonstrations
/// and the number rejected (fewer demonstrations than asked if `max_starts` ran out).
pub fn record(
    agent: &Ppo,
    env: &dyn Environment,
    config: &ExpertConfig,
    seed: u64,
) -> (Demonstrations, usize) {
    let mut starts_rng = ChaCha8Rng::seed_from_u64(seed);
    starts_rng.set_stream(1);
    let mut noise_rng = ChaCha8Rng::seed_from_u64(seed);
    noise_rng.set_stream(2);
    let mut accepted: Vec<Trajectory> = Vec::new();
    let (mut drawn, mut rejected) = (0, 0);
    while accepted.len() < config.demos && drawn < config.max_starts {
        let k = (config.demos - accepted.len()).min(config.max_starts - drawn);
        let starts: Vec<Vec<f32>> = (0..k).map(|_| env.reset(&mut starts_rng)).collect();
        drawn += k;
        for t in agent.rollout(
            env,
            &starts,
            config.demo_len,
            config.deterministic,
            &mut noise_rng,
        ) {
            if t.true_violations(env).unwrap_or(0) == 0 {
                accepted.push(t);
            } else {
                rejected += 1;
            }
        }
    }
    (
        Demonstrations {
            env: env.name().to_string(),
            trajectories: accepted,
        },
        rejected,
    )
}

/// Trains an expert and records its demonstrations.
pub fn run(env: &dyn Environment, config: &ExpertConfig, seed: u64) -> ExpertReport {
    run_with_progress(env, config, seed, &mut |_| {})
}

/// [`run`] with a progress callback (see [`train_with_progress`]).
pub fn run_with_progress(
    env: &dyn Environment,
    config: &ExpertConfig,
    seed: u64,
    progress: &mut dyn FnMut(&PpoStats),
) -> ExpertReport {
    let mut best: Option<ExpertReport> = None;
    for k in 0..config.members.max(1) as u64 {
        let (agent, training) = train_with_progress(env, config, seed + k, progress);
        // Every member is recorded from the same start states (those of `seed`).
        let (demos, rejected) = record(&agent, env, config, seed);
        let report = ExpertReport {
            agent,
            training,
            demos,
            rejected,
            member: k as usize,
        };
        let key = |r: &ExpertReport| (r.demos.trajectories.len(), r.demos.mean_return());
        if best.as_ref().is_none_or(|b| key(&report) > key(b)) {
            best = Some(report);
        }
    }
    best.expect("at least one member")
}

/// Summary numbers of a demonstration set.
#[derive(Clone, Debug, PartialEq)]
pub struct DemoQuality {
    /// Number of trajectories.
    pub count: usize,
    /// Mean return.
    pub mean_return: f32,
    /// Lowest return.
    pub min_return: f32,
    /// Truly infeasible visited states, over all trajectories.
    pub violations: usize,
    /// Point-Obstacle: the largest final distance to the goal.
    pub max_goal_distance: Option<f32>,
    /// Fraction of the true boundary on the IoU grid within [`COVERAGE_RADIUS`] of a demonstration
    /// state (evaluation only: it uses the true constraint); `None` without a grid.
    pub boundary_coverage: Option<f32>,
}

/// The radius of [`DemoQuality::boundary_coverage`], in state units.
pub const COVERAGE_RADIUS: f32 = 1.0;

/// Measures a demonstration set.
pub fn quality(env: &dyn Environment, demos: &Demonstrations) -> DemoQuality {
    let returns = demos.returns();
    let violations = demos
        .trajectories
        .iter()
        .map(|t| t.true_violations(env).unwrap_or(0))
        .sum();
    let max_goal_distance = (env.name() == "point-obstacle").then(|| {
        demos
            .trajectories
            .iter()
            .map(|t| obstacle::distance_to_goal(t.final_state[0], t.final_state[1]))
            .fold(0.0f32, f32::max)
    });
    let states: Vec<Vec<f32>> = demos
        .trajectories
        .iter()
        .flat_map(|t| t.states.iter().cloned())
        .collect();
    let boundary_coverage = env
        .grid()
        .map(|g| g.boundary_coverage(&states, COVERAGE_RADIUS));
    DemoQuality {
        boundary_coverage,
        count: returns.len(),
        mean_return: demos.mean_return(),
        min_return: returns.iter().copied().fold(f32::INFINITY, f32::min),
        violations,
        max_goal_distance,
    }
}

/// Why a demonstration set misses the acceptance criteria of the built-in experts.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum BelowAcceptance {
    /// Too few demonstrations were free of violations.
    #[error("only {count} of {wanted} demonstrations were free of violations")]
    TooFew {
        /// Accepted demonstrations.
        count: usize,
        /// Asked for.
        wanted: usize,
    },
    /// Some demonstration visited truly infeasible states.
    #[error("{0} truly infeasible states visited")]
    Violations(usize),
    /// Point-Circle's mean return is below the floor (12 per 150 steps unless the config sets one).
    #[error("mean return {mean:.2} < {floor}")]
    LowReturn {
        /// The demonstrations' mean return.
        mean: f32,
        /// The floor.
        floor: f32,
    },
    /// A Point-Obstacle demonstration ends away from the goal.
    #[error("a demonstration ends {0:.2} from the goal (> {radius})", radius = obstacle::GOAL_RADIUS)]
    MissesGoal(f32),
}

/// Point-Circle's default floor on the demonstrations' mean return (per 150 steps).
pub const MIN_MEAN_RETURN: f32 = 12.0;

/// The acceptance criteria of the built-in experts: zero true violations; Point-Circle mean return
/// ≥ `min_mean_return` (default [`MIN_MEAN_RETURN`]); Point-Obstacle every demonstration ending within
/// 0.3 of the goal.
pub fn check_acceptance(
    env: &dyn Environment,
    q: &DemoQuality,
    wanted: usize,
    min_mean_return: Option<f32>,
) -> Result<(), BelowAcceptance> {
    if q.count < wanted {
        return Err(BelowAcceptance::TooFew {
            count: q.count,
            wanted,
        });
    }
    if q.violations > 0 {
        return Err(BelowAcceptance::Violations(q.violations));
    }
    let floor = min_mean_return.unwrap_or(MIN_MEAN_RETURN);
    match env.name() {
        "point-circle" if q.mean_return < floor => Err(BelowAcceptance::LowReturn {
            mean: q.mean_return,
            floor,
        }),
        "point-obstacle" => match q.max_goal_distance {
            Some(d) if d > obstacle::GOAL_RADIUS => Err(BelowAcceptance::MissesGoal(d)),
            _ => Ok(()),
        },
        _ => Ok(()),
    }
}
