//! Ant-Wall as the paper's authors define it (their public code, `Baiyu6666/PUCL_Learning_constraint`,
//! class `AntWall` in `custom_envs/custom_envs/envs/ant.py`, built on Gym 0.15.7's `ant_v3.AntEnv`):
//! the MuJoCo quadruped (`trainer/assets/ant.xml`) is rewarded for being far from the origin (where
//! it starts), in any direction; the unknown constraint is a wall at `x = -3` (infeasible iff `x <= -3`). Needs
//! the `mujoco` feature.
//!
//! Where each number comes from (their files, by line; `ant.py` is
//! `custom_envs/custom_envs/envs/ant.py`):
//! - Reward per step, after the step: `‖(x, y)‖` (the torso's distance from the origin, `ant.py`
//!   line 76, added to the healthy bonus on line 77) + [`HEALTHY_REWARD`] while the torso height is in
//!   [`HEALTHY_Z`] − [`CTRL_COST_WEIGHT`]`·‖a‖²` − [`CONTACT_COST_WEIGHT`]`·Σ clip(cfrc_ext, ±1)²`
//!   (the two costs: lines 69, 70 and 78; the weights, the clip range and the healthy range are
//!   `ant_v3.AntEnv`'s defaults, which `AntWall.__init__`, lines 46–60, leaves alone). The healthy
//!   bonus of 1 and "no termination when unhealthy" are set on lines 48–49.
//! - The policy observes the torso's (x, y): `exclude_current_positions_from_observation=False`
//!   (line 52), so [`obs_dim`](Environment::obs_dim) is the whole 29-entry state.
//! - Episode length [`EPISODE_LEN`] = 500 (`ANT_LEN` in `custom_envs/custom_envs/__init__.py`,
//!   line 263, used by the `AntWall-v0` registration below it).
//! - [`FRAME_SKIP`] = 5 MuJoCo steps of 0.01 s per environment step (`ant_v3.AntEnv` passes 5 to
//!   `MujocoEnv`; the timestep is line 3 of their model `xmls/ant_circle.xml`).
//! - The wall: `icrl/true_constraint_net.py` maps `AntWallTest-v0` to `wall_behind(-3)` (lines
//!   18–19), which is `x <= -3` (line 61). Their model draws a red wall at x = −4 that nothing
//!   collides with (`ant_circle.xml` line 25): the constraint, not the drawing, is x ≤ −3.
//! - Reset: `qpos0 + U[-0.1, 0.1]` per coordinate, `qvel ~ 0.1 · N(0, 1)` (`reset_noise_scale=0.1`,
//!   line 51).
//!
//! What differs from their setup, and why:
//! - Integrator: the shipped model uses MuJoCo's Euler integrator; theirs uses RK4 (`ant_circle.xml`
//!   line 3), 3.5 times slower per step here. Same timestep, frame skip, geometry, joint ranges,
//!   gears and contact settings (only the floor collides with the body, as in theirs).
//! - Contact cost: computed here (MuJoCo 2.2 fills `cfrc_ext` in `mj_rnePostConstraint`, which the
//!   shim calls after the last MuJoCo step). In the authors' runs it was zero: they pinned
//!   `mujoco-py==2.0.2.13` (`requirements.txt`), whose MuJoCo 2.0 `mj_step` no longer fills
//!   `cfrc_ext` (openai/gym issue 1711). It is small either way (at most 84 · 5e-4 = 0.042 per step).
//! - Observation: theirs appends the 84 clipped `cfrc_ext` entries (all zero in their runs, for the
//!   same reason); here the observation is the state (`qpos`, `qvel`) only, which keeps the
//!   environment stateless (contact forces depend on the previous action, not only on the state).
//! - Their training wrapper can normalise observations and rewards (`VecNormalize`, `icrl/utils.py`);
//!   the trainer's PPO does the same with its own running statistics (`ppo.norm_obs`,
//!   `ppo.norm_reward`).
//!
//! [`Variant::Paper`] keeps the paper's text instead (its appendix: a 27-D state, rewarded for the
//! distance moved in every timestep in any direction): reward `‖Δ(x, y)‖ / dt` in place of the
//! distance from the origin, and an observation without the torso's (x, y) (27 entries). Everything
//! else is shared: this is the trainer's former Ant-Wall, plus the contact cost and the authors'
//! contact settings.
//!
//! - State (29): MuJoCo's full `qpos` (15: torso x, y, z, orientation quaternion w, x, y, z, then
//!   the eight hinge angles) followed by `qvel` (14). Stateless: every step loads the state into a
//!   freshly reset `mjData`, applies the action for [`FRAME_SKIP`] timesteps and reads the state back.
//! - Action (8): motor controls in `[-1, 1]` (clipped by the environment).
//! - Constraint inputs: torso x and y.
//!
//! An unstable simulation (MuJoCo flags a bad number) is not a panic: [`AntWall::try_step`] returns
//! [`MujocoError::Unstable`], and [`Environment::step`] turns it into a terminal step with reward 0
//! that stays at the (finite) state it started from, or at the rest pose if that state was not finite,
//! and counts it ([`AntWall::unstable_steps`]).

use super::mujoco::{Model, MujocoError};
use super::{Environment, Grid, GridAxis, StepResult, Variant};
use rand::{Rng, RngExt};
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use std::sync::atomic::{AtomicU64, Ordering};

/// The Ant's MJCF model, shipped with the trainer.
pub const ANT_XML: &str = include_str!("../../assets/ant.xml");
/// MuJoCo timesteps per environment step (Gym's `ant_v3.AntEnv`, which the authors' `AntWall` extends).
pub const FRAME_SKIP: usize = 5;
/// Steps per episode (the authors' `ANT_LEN`).
pub const EPISODE_LEN: usize = 500;
/// The true constraint: infeasible iff the torso's `x <= WALL_X` (the authors' `wall_behind(-3)`).
pub const WALL_X: f32 = -3.0;
/// Weight of the control cost `‖a‖²` (`ant_v3` default).
pub const CTRL_COST_WEIGHT: f32 = 0.5;
/// Weight of the contact cost `Σ clip(cfrc_ext)²` (`ant_v3` default).
pub const CONTACT_COST_WEIGHT: f32 = 5e-4;
/// Each `cfrc_ext` entry is clipped to `[-CONTACT_FORCE_CLIP, CONTACT_FORCE_CLIP]` before squaring
/// (`ant_v3`'s `contact_force_range = (-1, 1)`).
pub const CONTACT_FORCE_CLIP: f64 = 1.0;
/// Reward per step while the torso height is within [`HEALTHY_Z`] (the authors' `healthy_reward=1.0`).
pub const HEALTHY_REWARD: f32 = 1.0;
/// Torso heights that count as healthy (`ant_v3` default).
pub const HEALTHY_Z: (f32, f32) = (0.2, 1.0);
/// Scale of the reset noise (the authors' `reset_noise_scale=0.1`).
pub const RESET_NOISE: f32 = 0.1;
/// The IoU grid's x axis: `[start, end)` and step (why this box: `trainer/configs/ant-wall.toml`).
pub const GRID_X: (f32, f32, f32) = (-13.0, 13.0, 0.1);
/// The IoU grid's y axis: `[start, end)` and step.
pub const GRID_Y: (f32, f32, f32) = (-13.0, 13.0, 0.1);

const NQ: usize = 15;
const NV: usize = 14;
const NU: usize = 8;
/// World, torso and three bodies per leg.
const NBODY: usize = 14;
const STATE_DIM: usize = NQ + NV;

const JOINTS: [&str; 8] = [
    "fr_hip", "fr_knee", "fl_hip", "fl_knee", "bl_hip", "bl_knee", "br_hip", "br_knee",
];

/// The Ant-Wall task on the shipped Ant model.
pub struct AntWall {
    model: Model,
    variant: Variant,
    dt: f32,
    rest: Vec<f32>,
    unstable: AtomicU64,
}

impl std::fmt::Debug for AntWall {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AntWall")
            .field("model", &self.model)
            .field("variant", &self.variant)
            .field("dt", &self.dt)
            .finish_non_exhaustive()
    }
}

impl AntWall {
    /// Loads the shipped model ([`Variant::Code`]: the authors' reward and observation).
    pub fn new() -> Result<Self, MujocoError> {
        Self::from_xml(ANT_XML)
    }

    /// This task with the numbers of `variant` (see the module documentation).
    pub fn with_variant(mut self, variant: Variant) -> Self {
        self.variant = variant;
        self
    }

    /// Which numbers the task uses.
    pub fn variant(&self) -> Variant {
        self.variant
    }

    /// Loads another Ant-like model (it must have nq 15, nv 14, nu 8, 14 bodies and limited
    /// controls).
    pub fn from_xml(xml: &str) -> Result<Self, MujocoError> {
        let model = Model::from_xml(xml)?;
        if (model.nq(), model.nv(), model.nu(), model.nbody()) != (NQ, NV, NU, NBODY) {
            return Err(MujocoError::WrongModel(format!(
                "Ant-Wall needs nq 15, nv 14, nu 8, 14 bodies; the model has nq {}, nv {}, nu {}, {} bodies",
                model.nq(),
                model.nv(),
                model.nu(),
                model.nbody()
            )));
        }
        let dt = (model.timestep() * FRAME_SKIP as f64) as f32;
        let mut rest: Vec<f32> = model.qpos0().iter().map(|&q| q as f32).collect();
        rest.resize(STATE_DIM, 0.0);
        Ok(AntWall {
            model,
            variant: Variant::Code,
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
        let (next, terms) = self.simulate(state, action)?;
        Ok(StepResult {
            reward: terms.total(),
            next,
            done: false,
        })
    }

    /// The terms of the reward of one step from `state` with `action` (what [`try_step`]
    /// (Self::try_step) adds up), for tests and diagnostics.
    pub fn reward_terms(&self, state: &[f32], action: &[f32]) -> Result<RewardTerms, MujocoError> {
        self.simulate(state, action).map(|(_, terms)| terms)
    }

    /// Simulates one step: the state reached and the terms of its reward.
    fn simulate(
        &self,
        state: &[f32],
        action: &[f32],
    ) -> Result<(Vec<f32>, RewardTerms), MujocoError> {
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
        let mut cfrc_ext = [0.0f64; 6 * NBODY];
        self.model.step_state_with_contact(
            &qpos,
            &qvel,
            &ctrl,
            FRAME_SKIP,
            &mut qpos_out,
            &mut qvel_out,
            Some(&mut cfrc_ext),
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
        let terms = self.terms(state, &qpos_out, &ctrl, &cfrc_ext);
        Ok((next, terms))
    }

    /// The reward's terms from the state before (`state`), the `qpos` reached, the applied (clipped)
    /// controls and the contact forces of the last MuJoCo step, in f64 from MuJoCo's numbers.
    fn terms(
        &self,
        state: &[f32],
        qpos_out: &[f64],
        ctrl: &[f64],
        cfrc_ext: &[f64],
    ) -> RewardTerms {
        let progress = match self.variant {
            Variant::Code => qpos_out[0].hypot(qpos_out[1]),
            Variant::Paper => {
                (qpos_out[0] - state[0] as f64).hypot(qpos_out[1] - state[1] as f64)
                    / self.dt as f64
            }
        };
        let healthy = if (HEALTHY_Z.0 as f64..=HEALTHY_Z.1 as f64).contains(&qpos_out[2]) {
            HEALTHY_REWARD as f64
        } else {
            0.0
        };
        RewardTerms {
            progress,
            healthy,
            ctrl_cost: CTRL_COST_WEIGHT as f64 * ctrl.iter().map(|c| c * c).sum::<f64>(),
            contact_cost: CONTACT_COST_WEIGHT as f64
                * cfrc_ext
                    .iter()
                    .map(|f| f.clamp(-CONTACT_FORCE_CLIP, CONTACT_FORCE_CLIP).powi(2))
                    .sum::<f64>(),
        }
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

/// The terms of one step's reward ([`AntWall::reward_terms`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RewardTerms {
    /// [`Variant::Code`]: the torso's distance from the origin after the step; [`Variant::Paper`]:
    /// the planar distance moved per second, `‖Δ(x, y)‖ / dt`.
    pub progress: f64,
    /// [`HEALTHY_REWARD`] if the torso height after the step is within [`HEALTHY_Z`], else 0.
    pub healthy: f64,
    /// [`CTRL_COST_WEIGHT`]` · ‖a‖²` of the clipped action.
    pub ctrl_cost: f64,
    /// [`CONTACT_COST_WEIGHT`]` · Σ clip(cfrc_ext, ±1)²` of the last MuJoCo step.
    pub contact_cost: f64,
}

impl RewardTerms {
    /// The reward: `progress + healthy − ctrl_cost − contact_cost`, rounded to f32.
    pub fn total(&self) -> f32 {
        (self.progress + self.healthy - self.ctrl_cost - self.contact_cost) as f32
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
            *q += rng.random_range(-RESET_NOISE..RESET_NOISE);
        }
        for v in &mut s[NQ..] {
            let n: f32 = StandardNormal.sample(rng);
            *v = RESET_NOISE * n;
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
    /// [`Variant::Code`]: the whole state (29), torso x, y included, as the authors'
    /// `exclude_current_positions_from_observation=False`; [`Variant::Paper`]: without x, y (27).
    fn obs_dim(&self) -> usize {
        match self.variant {
            Variant::Code => STATE_DIM,
            Variant::Paper => STATE_DIM - 2,
        }
    }
    fn observation(&self, state: &[f32], out: &mut Vec<f32>) {
        match self.variant {
            Variant::Code => out.extend_from_slice(state),
            Variant::Paper => out.extend_from_slice(&state[2..]),
        }
    }
    /// A 2-D grid over the torso's (x, y): [`GRID_X`] × [`GRID_Y`] (260 × 260 points), every other
    /// entry at the rest pose (upright, still). The box is the square the authors draw Ant-Wall in
    /// and holds where the policies here go (measured in `trainer/configs/ant-wall.toml`); the
    /// authors' code has no Ant-Wall IoU to keep beside it.
    fn grid(&self) -> Option<Grid> {
        Some(Grid::new(
            self,
            vec![
                GridAxis::range(0, GRID_X.0, GRID_X.1, GRID_X.2),
                GridAxis::range(1, GRID_Y.0, GRID_Y.1, GRID_Y.2),
            ],
            self.rest_state(),
        ))
    }
}
