//! pucl-trainer: learns a robot's safety constraint from demonstrations.
//!
//! This crate's reinforcement-learning half:
//! - [`env`]: the [`Environment`](env::Environment) trait, batched stepping, the IoU grid, and the
//!   built-in Point-Circle and Point-Obstacle;
//! - [`cost`]: the pluggable constraint cost of PPO-penalty;
//! - [`ppo`]: PPO-penalty on burn;
//! - [`demos`]: demonstration CSV files, start states and returns;
//! - [`expert`]: training experts with the true constraint and recording demonstrations.
//!
//! The burn backend is chosen in one place, [`backend`].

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
pub mod rng;
pub mod sign;
pub mod train;
pub mod trajectory;

pub use cost::{Cost, NoCost, TrueCost};
pub use demos::{DemoError, Demonstrations};
pub use env::{by_name, Environment, StepResult, Variant, VecEnv};
pub use ppo::{Ppo, PpoConfig, PpoStats};
pub use trajectory::Trajectory;
