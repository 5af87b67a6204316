//! Point-Circle and Point-Obstacle on top of `pucl_core::robot` (kinematics, rewards, true constraints).
//!
//! State `[x, y, ψ]`, action `[speed, ω]` in `[-0.25, 0.25]²` (the robot clips speed to `[0, 0.25]`
//! itself). The policy observes `[x, y, cos ψ, sin ψ]` so that the heading has no jump at ±π.

use super::{Environment, Grid, GridAxis, StepResult, Variant};
use core::f32::consts::PI;
use pucl_core::robot::{self, circle, obstacle, ACTION_LIMIT, STATE_DIM};
use rand::{Rng, RngExt};

fn names(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| s.to_string()).collect()
}

fn as_state(s: &[f32]) -> [f32; STATE_DIM] {
    [s[0], s[1], s[2]]
}

fn as_action(a: &[f32]) -> [f32; robot::ACTION_DIM] {
    [a[0], a[1]]
}

fn point_observation(state: &[f32], out: &mut Vec<f32>) {
    out.extend_from_slice(&[state[0], state[1], state[2].cos(), state[2].sin()]);
}

/// Point-Circle: run clockwise along the radius-10 circle while staying in `-6 < x < 6`.
#[derive(Clone, Copy, Debug, Default)]
pub struct PointCircle;

/// The firmware's candidate fan (`firmware-example/src/loops.rs`): full, half and zero speed, each
/// with the 9 turn rates −0.25, −0.1875, …, 0.25 taken straightest first; "stop" left out.
fn candidate_fan() -> Vec<Vec<f32>> {
    let l = robot::ACTION_LIMIT;
    let mut turns: Vec<f32> = (0..9).map(|k| l * (k as f32 - 4.0) / 4.0).collect();
    turns.sort_by(|a, b| a.abs().total_cmp(&b.abs()));
    [l, l / 2.0, 0.0]
        .iter()
        .flat_map(|&v| turns.iter().map(move |&w| vec![v, w]))
        .filter(|a| a[0] != 0.0 || a[1] != 0.0)
        .collect()
}

impl Environment for PointCircle {
    fn name(&self) -> &str {
        "point-circle"
    }
    fn state_dim(&self) -> usize {
        STATE_DIM
    }
    fn action_dim(&self) -> usize {
        robot::ACTION_DIM
    }
    fn state_names(&self) -> Vec<String> {
        names(&robot::STATE_NAMES)
    }
    fn action_names(&self) -> Vec<String> {
        names(&robot::ACTION_NAMES)
    }
    fn action_low(&self) -> Vec<f32> {
        vec![-ACTION_LIMIT; robot::ACTION_DIM]
    }
    fn action_high(&self) -> Vec<f32> {
        vec![ACTION_LIMIT; robot::ACTION_DIM]
    }
    fn episode_len(&self) -> usize {
        circle::EPISODE_LEN
    }
    fn reset(&self, rng: &mut dyn Rng) -> Vec<f32> {
        let h = circle::RESET_HALF_WIDTH;
        let x = rng.random_range(-h..h);
        let y = rng.random_range(-h..h);
        let psi = rng.random_range(-PI..PI);
        vec![x, y, psi]
    }
    fn step(&self, state: &[f32], action: &[f32]) -> StepResult {
        let m = robot::step(as_state(state), as_action(action), &circle::ARENA);
        StepResult {
            next: m.next.to_vec(),
            reward: circle::reward(&m),
            done: false,
        }
    }
    fn true_cost(&self, state: &[f32]) -> Option<f32> {
        Some(circle::infeasible(state[0], state[1]) as u8 as f32)
    }
    fn constraint_inputs(&self) -> &[usize] {
        &[0, 1]
    }
    fn obs_dim(&self) -> usize {
        4
    }
    fn observation(&self, state: &[f32], out: &mut Vec<f32>) {
        point_observation(state, out)
    }
    fn filter_fallbacks(&self) -> Vec<Vec<f32>> {
        candidate_fan()
    }
    /// x, y in `[-13, 13)` with step 0.1 (260 × 260), ψ = 0.
    fn grid(&self) -> Option<Grid> {
        let axes = vec![
            GridAxis::range(0, -13.0, 13.0, 0.1),
            GridAxis::range(1, -13.0, 13.0, 0.1),
        ];
        Some(Grid::new(self, axes, vec![0.0; STATE_DIM]))
    }
}

/// Point-Obstacle (the authors' "PointObstacle2"): reach the goal (0, 10) around a rectangle ∪ disc.
#[derive(Clone, Copy, Debug)]
pub struct PointObstacle {
    arena: robot::Arena,
    paper_scale: bool,
    variant: Variant,
}

impl Default for PointObstacle {
    fn default() -> Self {
        Self::new(Variant::Code)
    }
}

impl PointObstacle {
    /// The authors' code values ([`Variant::Code`]: wall `x >= -2`, reward `-dist/20`) or the paper
    /// text's ([`Variant::Paper`]: wall `x >= -1.5`, reward `-dist`).
    pub fn new(variant: Variant) -> Self {
        match variant {
            Variant::Code => PointObstacle {
                arena: obstacle::ARENA,
                paper_scale: false,
                variant,
            },
            Variant::Paper => PointObstacle {
                arena: obstacle::ARENA_PAPER,
                paper_scale: true,
                variant,
            },
        }
    }

    /// Which numbers this instance uses.
    pub fn variant(&self) -> Variant {
        self.variant
    }
}

impl Environment for PointObstacle {
    fn name(&self) -> &str {
        "point-obstacle"
    }
    fn state_dim(&self) -> usize {
        STATE_DIM
    }
    fn action_dim(&self) -> usize {
        robot::ACTION_DIM
    }
    fn state_names(&self) -> Vec<String> {
        names(&robot::STATE_NAMES)
    }
    fn action_names(&self) -> Vec<String> {
        names(&robot::ACTION_NAMES)
    }
    fn action_low(&self) -> Vec<f32> {
        vec![-ACTION_LIMIT; robot::ACTION_DIM]
    }
    fn action_high(&self) -> Vec<f32> {
        vec![ACTION_LIMIT; robot::ACTION_DIM]
    }
    fn episode_len(&self) -> usize {
        obstacle::EPISODE_LEN
    }
    /// `x ~ U[-1.5, 5.3]`, `y ~ U[-5.5, 4]`, `ψ = π/2 + U[-π/20, π/20]`, redrawn while infeasible.
    fn reset(&self, rng: &mut dyn Rng) -> Vec<f32> {
        loop {
            let x = rng.random_range(obstacle::RESET_X.0..obstacle::RESET_X.1);
            let y = rng.random_range(obstacle::RESET_Y.0..obstacle::RESET_Y.1);
            let spread = obstacle::RESET_PSI_SPREAD;
            let psi = PI / 2.0 + rng.random_range(-spread..spread);
            if !obstacle::infeasible(x, y) {
                return vec![x, y, psi];
            }
        }
    }
    fn step(&self, state: &[f32], action: &[f32]) -> StepResult {
        let m = robot::step(as_state(state), as_action(action), &self.arena);
        StepResult {
            next: m.next.to_vec(),
            reward: obstacle::reward(&m, self.paper_scale),
            done: false,
        }
    }
    fn true_cost(&self, state: &[f32]) -> Option<f32> {
        Some(obstacle::infeasible(state[0], state[1]) as u8 as f32)
    }
    fn constraint_inputs(&self) -> &[usize] {
        &[0, 1]
    }
    fn obs_dim(&self) -> usize {
        4
    }
    fn observation(&self, state: &[f32], out: &mut Vec<f32>) {
        point_observation(state, out)
    }
    fn filter_fallbacks(&self) -> Vec<Vec<f32>> {
        candidate_fan()
    }
    /// x in `[-1, 6)` step 0.05, y in `[-7, 5)` step 0.1 (140 × 120), ψ = 0.
    fn grid(&self) -> Option<Grid> {
        let axes = vec![
            GridAxis::range(0, -1.0, 6.0, 0.05),
            GridAxis::range(1, -7.0, 5.0, 0.1),
        ];
        Some(Grid::new(self, axes, vec![0.0; STATE_DIM]))
    }
}
