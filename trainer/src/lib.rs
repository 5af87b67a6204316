//! pucl-trainer: learns a robot's safety constraint from demonstrations and exports it as a `.pucl`
//! model for `pucl-core` (the `pucl` binary is the command line over this library).
//!
//! The pieces, in the order a run uses them (the README's "Where each idea lives" maps every concept
//! to its file):
//! - [`config`]: the training configuration (`trainer/configs/*.toml`, `--set` overrides);
//! - [`env`]: the stateless [`Environment`](env::Environment) trait, batched stepping, the IoU grid,
//!   Point-Circle, Point-Obstacle and (feature `mujoco`) Ant-Wall; [`cost`]: the pluggable cost;
//! - [`demos`], [`trajectory`]: demonstration files and trajectories; [`expert`]: experts trained
//!   with the true constraint that record demonstrations;
//! - [`ppo`]: PPO-penalty on burn (the backend is chosen in one place, [`backend`]);
//! - [`pu`]: the paper's pieces — classifier ζθ, threshold `d = 0.5·f`, policy filter, memories;
//!   [`learners`]: the constraint learners behind one trait;
//! - [`train`]: the iteration loop and its checkpoints; [`job`]: `pucl train` around it;
//!   [`vote`]: independent peer runs whose final ζθ decide by majority (`vote = K`);
//! - [`conservative`]: the conservative verdict exported by default; [`export`]: quantisation and
//!   the model files; [`sign`], [`inspect`], [`read`]: signing, describing and reading model files;
//! - [`experiment`]: methods × seeds with tables and curves; [`metrics`], [`plot`]: evaluation;
//! - [`atomic`], [`rng`], [`validate`]: atomic writes, seeded streams, configuration range checks.

pub mod atomic;
pub mod backend;
pub mod config;
pub mod conservative;
pub mod cost;
pub mod demos;
pub mod env;
pub mod experiment;
pub mod expert;
pub mod export;
pub mod inspect;
pub mod job;
pub mod learners;
pub mod metrics;
pub mod plot;
pub mod ppo;
pub mod pu;
pub mod read;
pub mod rng;
pub mod sign;
pub mod skip;
pub mod train;
pub mod trajectory;
pub mod upgrade;
pub mod validate;
pub mod vote;

pub use cost::{Cost, NoCost, TrueCost};
pub use demos::{DemoError, Demonstrations};
pub use env::{by_name, Environment, StepResult, Variant, VecEnv};
pub use ppo::{Ppo, PpoConfig, PpoStats};
pub use trajectory::Trajectory;
