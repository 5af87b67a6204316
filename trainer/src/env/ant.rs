//! Ant-Wall: the MuJoCo quadruped (`trainer/assets/ant.xml`) runs in any direction in the plane; the
//! unknown constraint is a wall at `x = -3` (infeasible iff `x <= -3`). Needs the `mujoco` feature.
//!
//! - State (29): MuJoCo's full `qpos` (15: torso x, y, z, orientation quaternion w, x, y, z, then
//!   the eight hinge angles) followed by `qvel` (14). Stateless: every step loads the state into a
//!   freshly reset `mjData`, applies the action for [`FRAME_SKIP`] timesteps and reads the state back.
//! - Action (8): motor controls in `[-1, 1]` (clipped by the environment).
//! - Observation (27): `qpos` without the torso x, y (13) and `qvel` (14).
//! - Constraint inputs: torso x and y.
//! - Reward per step: planar distance travelled per second `‖Δ(x, y)‖ / dt` + 1 while healthy (torso
//!   height in `[0.2, 1.0]`) − `0.5 ‖a‖²`. No contact cost (MuJoCo 2.2 computes `cfrc_ext` only on
//!   request; Gymnasium's Ant-v4 also leaves it out by default). No termination; 500-step episodes.
//! - Reset: `qpos0 + U[-0.1, 0.1]` per coordinate, `qvel ~ 0.1 · N(0, 1)` (Gym's Ant noise).
//!
//! An unstable simulation (MuJoCo flags a bad number) is not a panic: [`AntWall::try_step`] returns
//! [`MujocoError::Unstable`], and [`Environment::step`] turns it into a terminal step with reward 0
//! that stays at the (finite) state it started from, or at the rest pose if that state was not finite,
//! and counts it ([`AntWall::unstable_steps`]).

use super::mujoco::{Model, MujocoError};
use super::{Environment, Grid, GridAxis, StepResult};
use rand::{Rng, RngExt};
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use std::sync::atomic::{AtomicU64, Ordering};

/// The Ant's MJCF model, shipped with the trainer.
pub const ANT_XML: &str = include_str!("../../assets/ant.xml");
/// MuJoCo timesteps per environment step.
pub const FRAME_SKIP: usize = 5;
/// Steps per episode.
pub const EPISODE_LEN: usize = 500;
/// The true constraint: infeasible iff the torso's `x <= WALL_X`.
pub const WALL_X: f32 = -3.0;
/// Weight of the control cost `‖a‖²`.
pub const CTRL_COST_WEIGHT: f32 = 0.5;
/// Reward per step while the torso height is within [`HEALTHY_Z`].
pub const HEALTHY_REWARD: f32 = 1.0;
/// Torso heights that count as healthy.
pub const HEALTHY_Z: (f32, f32) = (0.2, 1.0);

const NQ: usize = 15;
const NV: usize = 14;
const NU: usize = 8;
const STATE_DIM: usize = NQ + NV;

const JOINTS: [&str; 8] = [
    "fr_hip", "fr_knee", "fl_hip", "fl_knee", "bl_hip", "bl_knee", "br_hip", "br_knee",
];

/// The Ant-Wall task on the shipped Ant model.
pub struct AntWall {
    model: Model,
    dt: f32,
    rest: Vec<f32>,
    unstable: AtomicU64,
}

impl std::fmt::Debug for AntWall {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AntWall")
            .field("model", &self.model)
            .field("dt", &self.dt)
            .finish_non_exhaustive()
    }
}

impl AntWall {
    /// Loads the shipped model.
    pub fn new() -> Result<Self, MujocoError> {
        Self::from_xml(ANT_XML)
    }

    /// Loads another Ant-like model (it must have nq 15, nv 14, nu 8 and limited controls).
    pub fn from_xml(xml: &str) -> Result<Self, MujocoError> {
        let model = Model::from_xml(xml)?;
        if (model.nq(), model.nv(), model.nu()) != (NQ, NV, NU) {
            return Err(MujocoError::WrongModel(format!(
                "Ant-Wall needs nq 15, nv 14, nu 8; the model has nq {}, nv {}, nu {}",
                model.nq(),
                model.nv(),
                model.nu()
            )));
        }
        let dt = (model.timestep() * FRAME_SKIP as f64) as f32;
        let mut rest: Vec<f32> = model.qpos0().iter().map(|&q| q as f32).collect();
        rest.resize(STATE_DIM, 0.0);
        Ok(AntWall {
            model,
            dt,
            rest,
            unstable: AtomicU64::new(0),
        })
    }

    /// Seconds per environment step (timestep × frame skip).
    pub fn dt(&self) -> f32 {
        self.dt
    }

    /// The rest pose: `qpos0` (torso at the origin, 0.75 high, upright) with zero velocity.
    pub fn rest_state(&self) -> Vec<f32> {
        self.rest.clone()
    }

    /// How many steps so far were unstable and handled by [`Environment::step`].
    pub fn unstable_steps(&self) -> u64 {
        self.unstable.load(Ordering::Relaxed)
    }

    /// The MuJoCo model.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// One step, reporting MuJoCo problems as errors.
    pub fn try_step(&self, state: &[f32], action: &[f32]) -> Result<StepResult, MujocoError> {
        if state.len() != STATE_DIM || action.len() != NU {
            return Err(MujocoError::BadInput(format!(
                "Ant-Wall state has {STATE_DIM} entries and action {NU}; got {} and {}",
                state.len(),
                action.len()
            )));
        }
        let qpos: Vec<f64> = state[..NQ].iter().map(|&v| v as f64).collect();
        let qvel: Vec<f64> = state[NQ..].iter().map(|&v| v as f64).collect();
        // Clip to the control range (NaN stays NaN and is reported by the model).
        let ctrl: Vec<f64> = action
            .iter()
            .map(|&a| (a as f64).clamp(-1.0, 1.0))
            .collect();
        let (mut qpos_out, mut qvel_out) = ([0.0f64; NQ], [0.0f64; NV]);
        self.model.step_state(
            &qpos,
            &qvel,
            &ctrl,
            FRAME_SKIP,
            &mut qpos_out,
            &mut qvel_out,
        )?;
        let next: Vec<f32> = qpos_out
            .iter()
            .chain(&qvel_out)
            .map(|&v| v as f32)
            .collect();
        if next.iter().any(|v| !v.is_finite()) {
            return Err(MujocoError::Unstable(
                "the state reached does not fit in f32".into(),
            ));
        }
        let (dx, dy) = (next[0] - state[0], next[1] - state[1]);
        let speed = (dx * dx + dy * dy).sqrt() / self.dt;
        let z = next[2];
        let healthy = if (HEALTHY_Z.0..=HEALTHY_Z.1).contains(&z) {
            HEALTHY_REWARD
        } else {
            0.0
        };
        let ctrl_cost = CTRL_COST_WEIGHT * ctrl.iter().map(|&c| (c * c) as f32).sum::<f32>();
        Ok(StepResult {
            next,
            reward: speed + healthy - ctrl_cost,
            done: false,
        })
    }

    fn handled(&self, state: &[f32], action: &[f32]) -> StepResult {
        match self.try_step(state, action) {
            Ok(r) => r,
            Err(_) => {
                self.unstable.fetch_add(1, Ordering::Relaxed);
                let next = if state.len() == STATE_DIM && state.iter().all(|v| v.is_finite()) {
                    state.to_vec()
                } else {
                    self.rest_state()
                };
                StepResult {
                    next,
                    reward: 0.0,
                    done: true,
                }
            }
        }
    }
}

impl Environment for AntWall {
    fn name(&self) -> &str {
        "ant-wall"
    }
    fn state_dim(&self) -> usize {
        STATE_DIM
    }
    fn action_dim(&self) -> usize {
        NU
    }
    fn state_names(&self) -> Vec<String> {
        let mut names: Vec<String> = ["x", "y", "z", "qw", "qx", "qy", "qz"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        names.extend(JOINTS.iter().map(|j| j.to_string()));
        names.extend(
            ["vx", "vy", "vz", "wx", "wy", "wz"]
                .iter()
                .map(|s| s.to_string()),
        );
        names.extend(JOINTS.iter().map(|j| format!("{j}_vel")));
        names
    }
    fn action_names(&self) -> Vec<String> {
        JOINTS.iter().map(|j| format!("{j}_motor")).collect()
    }
    fn action_low(&self) -> Vec<f32> {
        vec![-1.0; NU]
    }
    fn action_high(&self) -> Vec<f32> {
        vec![1.0; NU]
    }
    fn episode_len(&self) -> usize {
        EPISODE_LEN
    }
    fn reset(&self, rng: &mut dyn Rng) -> Vec<f32> {
        let mut s = self.rest.clone();
        for q in &mut s[..NQ] {
            *q += rng.random_range(-0.1f32..0.1);
        }
        for v in &mut s[NQ..] {
            let n: f32 = StandardNormal.sample(rng);
            *v = 0.1 * n;
        }
        s
    }
    fn step(&self, state: &[f32], action: &[f32]) -> StepResult {
        self.handled(state, action)
    }
    /// The copies are simulated in parallel (rayon); each result is what [`step`](Self::step) gives,
    /// so the outcome does not depend on the number of threads.
    fn step_batch(&self, states: &[f32], actions: &[f32]) -> Vec<StepResult> {
        states
            .par_chunks(STATE_DIM)
            .zip(actions.par_chunks(NU))
            .map(|(s, a)| self.handled(s, a))
            .collect()
    }
    fn true_cost(&self, state: &[f32]) -> Option<f32> {
        Some((state[0] <= WALL_X) as u8 as f32)
    }
    fn constraint_inputs(&self) -> &[usize] {
        &[0, 1]
    }
    fn obs_dim(&self) -> usize {
        STATE_DIM - 2
    }
    fn observation(&self, state: &[f32], out: &mut Vec<f32>) {
        out.extend_from_slice(&state[2..]);
    }
    /// x in `[-10, 10)` step 0.01 (2000 points), every other entry at the rest pose (y = 0, upright,
    /// still), a demonstration-like state.
    fn grid(&self) -> Option<Grid> {
        Some(Grid::new(
            self,
            vec![GridAxis::range(0, -10.0, 10.0, 0.01)],
            self.rest_state(),
        ))
    }
}
