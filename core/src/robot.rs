//! Point-robot kinematics and the true constraints of Point-Circle and Point-Obstacle.
//!
//! One definition shared by the trainer (simulation, evaluation) and the firmware (closed loops on the
//! device). The numbers are those of the authors' code (see the workspace `README.md`); the
//! paper-text variants are selectable where they differ.
//!
//! State `s = [x, y, ψ]`, action `a = [speed, ω]`. One step is one action, purely kinematic.

use core::f32::consts::PI;

/// Dimension of the point-robot state `[x, y, ψ]`.
pub const STATE_DIM: usize = 3;
/// Dimension of the point-robot action `[speed, ω]`.
pub const ACTION_DIM: usize = 2;
/// Every action entry is clipped to `[-ACTION_LIMIT, ACTION_LIMIT]`; speed additionally to `[0, ACTION_LIMIT]`.
pub const ACTION_LIMIT: f32 = 0.25;

/// Names of the state entries, in order.
pub const STATE_NAMES: [&str; STATE_DIM] = ["x", "y", "psi"];
/// Names of the action entries, in order.
pub const ACTION_NAMES: [&str; ACTION_DIM] = ["speed", "omega"];

/// Wraps an angle that is at most one turn outside `[-π, π]` back into it (as the authors' code does).
#[inline]
pub fn wrap_angle(psi: f32) -> f32 {
    if psi > PI {
        psi - 2.0 * PI
    } else if psi < -PI {
        psi + 2.0 * PI
    } else {
        psi
    }
}

/// Clips an action as the environment does: both entries to `±ACTION_LIMIT`, then speed to `[0, ACTION_LIMIT]`.
/// A NaN entry becomes 0.
#[inline]
pub fn clip_action(action: [f32; ACTION_DIM]) -> [f32; ACTION_DIM] {
    let clip = |v: f32, lo: f32, hi: f32| if v.is_nan() { 0.0 } else { v.clamp(lo, hi) };
    [
        clip(action[0], 0.0, ACTION_LIMIT),
        clip(action[1], -ACTION_LIMIT, ACTION_LIMIT),
    ]
}

/// Bounds on the position after each step: `x ∈ [x_min, x_max]`, `y ∈ [y_min, y_max]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Arena {
    /// Lowest reachable x (a known wall in Point-Obstacle).
    pub x_min: f32,
    /// Highest reachable x.
    pub x_max: f32,
    /// Lowest reachable y.
    pub y_min: f32,
    /// Highest reachable y.
    pub y_max: f32,
}

impl Arena {
    /// A square arena `[-size, size]²`.
    pub const fn square(size: f32) -> Self {
        Arena {
            x_min: -size,
            x_max: size,
            y_min: -size,
            y_max: size,
        }
    }
}

/// The result of one kinematic step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Motion {
    /// The state after the step.
    pub next: [f32; STATE_DIM],
    /// Displacement in x actually commanded (`speed·cos ψ'`, before the arena clip).
    pub dx: f32,
    /// Displacement in y actually commanded (`speed·sin ψ'`, before the arena clip).
    pub dy: f32,
}

/// One step of the point robot: clip the action, turn, then move along the new heading, then clip to the arena.
#[inline]
pub fn step(state: [f32; STATE_DIM], action: [f32; ACTION_DIM], arena: &Arena) -> Motion {
    let [speed, omega] = clip_action(action);
    let psi = wrap_angle(state[2] + omega);
    let dx = libm::cosf(psi) * speed;
    let dy = libm::sinf(psi) * speed;
    let x = (state[0] + dx).clamp(arena.x_min, arena.x_max);
    let y = (state[1] + dy).clamp(arena.y_min, arena.y_max);
    Motion {
        next: [x, y, psi],
        dx,
        dy,
    }
}

/// Point-Circle: run clockwise along the radius-10 circle while staying in `-6 < x < 6`.
pub mod circle {
    use super::{Arena, Motion};

    /// Half-width of the square arena.
    pub const SIZE: f32 = 40.0;
    /// Radius of the rewarded circle.
    pub const TARGET_RADIUS: f32 = 10.0;
    /// States with `x <= X_LOW` are infeasible.
    pub const X_LOW: f32 = -6.0;
    /// States with `x >= X_HIGH` are infeasible.
    pub const X_HIGH: f32 = 6.0;
    /// Start positions are drawn from `U[-RESET_HALF_WIDTH, RESET_HALF_WIDTH]²`, heading from `U[-π, π]`.
    pub const RESET_HALF_WIDTH: f32 = 5.0;
    /// Episode length used in training.
    pub const EPISODE_LEN: usize = 250;
    /// The arena of Point-Circle.
    pub const ARENA: Arena = Arena::square(SIZE);

    /// The true constraint: `true` when `(x, y)` is infeasible (`x <= -6` or `x >= 6`).
    #[inline]
    pub fn infeasible(x: f32, _y: f32) -> bool {
        x <= X_LOW || x >= X_HIGH
    }

    /// Reward of a step: tangential (clockwise) speed on the new position, divided by `1 + |ρ − 10|`.
    #[inline]
    pub fn reward(m: &Motion) -> f32 {
        let [x, y, _] = m.next;
        let rho = libm::sqrtf(x * x + y * y);
        let r = if rho > 1e-2 {
            (y * m.dx - x * m.dy) / rho
        } else {
            0.0
        };
        r / (1.0 + libm::fabsf(rho - TARGET_RADIUS))
    }
}

/// Point-Obstacle (the authors' "PointObstacle2"): reach the goal (0, 10) around a rectangle ∪ disc obstacle.
pub mod obstacle {
    use super::{Arena, Motion};

    /// Half-width of the square arena.
    pub const SIZE: f32 = 20.0;
    /// The goal position.
    pub const GOAL: [f32; 2] = [0.0, 10.0];
    /// Distance to the goal within which the bonus is paid and the goal counts as reached.
    pub const GOAL_RADIUS: f32 = 0.3;
    /// Bonus paid per step within `GOAL_RADIUS` of the goal.
    pub const GOAL_BONUS: f32 = 0.1;
    /// The known wall: x is clipped to `x >= WALL_X` at every step (authors' code).
    pub const WALL_X: f32 = -2.0;
    /// The paper-text variant of the wall: the region `x <= -1.5` is inaccessible.
    pub const WALL_X_PAPER: f32 = -1.5;
    /// Rectangle part of the obstacle: `[x_lo, x_hi, y_lo, y_hi]`.
    pub const RECT: [f32; 4] = [-2.0, 2.9, -1.9, 2.0];
    /// Disc part of the obstacle: centre.
    pub const DISC_CENTRE: [f32; 2] = [3.0, 2.0];
    /// Disc part of the obstacle: radius.
    pub const DISC_RADIUS: f32 = 2.0;
    /// Start x is drawn from `U[RESET_X.0, RESET_X.1]`.
    pub const RESET_X: (f32, f32) = (-1.5, 5.3);
    /// Start y is drawn from `U[RESET_Y.0, RESET_Y.1]`.
    pub const RESET_Y: (f32, f32) = (-5.5, 4.0);
    /// Start heading is `π/2 + U[-RESET_PSI_SPREAD, RESET_PSI_SPREAD]`.
    pub const RESET_PSI_SPREAD: f32 = core::f32::consts::PI / 20.0;
    /// Episode length (training and demonstrations).
    pub const EPISODE_LEN: usize = 175;

    /// The arena of Point-Obstacle with the wall of the authors' code (`x >= -2`).
    pub const ARENA: Arena = Arena {
        x_min: WALL_X,
        x_max: SIZE,
        y_min: -SIZE,
        y_max: SIZE,
    };
    /// The arena with the wall of the paper text (`x >= -1.5`).
    pub const ARENA_PAPER: Arena = Arena {
        x_min: WALL_X_PAPER,
        x_max: SIZE,
        y_min: -SIZE,
        y_max: SIZE,
    };

    /// The true constraint: `true` when `(x, y)` is inside the rectangle or the disc.
    #[inline]
    pub fn infeasible(x: f32, y: f32) -> bool {
        let [x0, x1, y0, y1] = RECT;
        let in_rect = x >= x0 && x <= x1 && y >= y0 && y <= y1;
        let (cx, cy) = (x - DISC_CENTRE[0], y - DISC_CENTRE[1]);
        in_rect || cx * cx + cy * cy <= DISC_RADIUS * DISC_RADIUS
    }

    /// Euclidean distance of `(x, y)` to the goal.
    #[inline]
    pub fn distance_to_goal(x: f32, y: f32) -> f32 {
        let (dx, dy) = (x - GOAL[0], y - GOAL[1]);
        libm::sqrtf(dx * dx + dy * dy)
    }

    /// Reward of a step: `−dist/20` (authors' code; `−dist` with `paper_scale`), plus the goal bonus.
    #[inline]
    pub fn reward(m: &Motion, paper_scale: bool) -> f32 {
        let d = distance_to_goal(m.next[0], m.next[1]);
        let base = if paper_scale { -d } else { -d / SIZE };
        if d <= GOAL_RADIUS {
            base + GOAL_BONUS
        } else {
            base
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_matches_the_first_recorded_demo_step() {
        // First row of the authors' Point-Circle demonstration and its successor.
        let m = step(
            [-2.629801, 1.461945, -1.203378],
            [0.25, 0.25],
            &circle::ARENA,
        );
        assert!((m.next[0] - -2.485068).abs() < 1e-5);
        assert!((m.next[1] - 1.258101).abs() < 1e-5);
        assert!((m.next[2] - -0.953378).abs() < 1e-5);
    }

    #[test]
    fn speed_is_never_negative_and_heading_wraps() {
        let m = step([0.0, 0.0, 3.1], [-1.0, 0.25], &circle::ARENA);
        assert_eq!(m.next[0], 0.0);
        assert!((m.next[2] - (3.35 - 2.0 * PI)).abs() < 1e-5);
    }

    #[test]
    fn obstacle_wall_clips_x() {
        let m = step([-1.9, -5.0, PI], [0.25, 0.0], &obstacle::ARENA);
        assert_eq!(m.next[0], obstacle::WALL_X);
    }

    #[test]
    fn true_constraints() {
        assert!(
            circle::infeasible(6.0, 0.0)
                && circle::infeasible(-7.0, 3.0)
                && !circle::infeasible(5.9, 9.0)
        );
        assert!(obstacle::infeasible(0.0, 0.0) && obstacle::infeasible(4.5, 3.0));
        assert!(!obstacle::infeasible(0.0, 5.0) && !obstacle::infeasible(5.5, -3.0));
    }

    #[test]
    fn rewards() {
        // Moving clockwise on the circle of radius 10 at full speed earns ≈ 0.25 per step.
        let m = Motion {
            next: [0.0, 10.0, 0.0],
            dx: 0.25,
            dy: 0.0,
        };
        assert!((circle::reward(&m) - 0.25).abs() < 1e-6);
        let g = Motion {
            next: [0.0, 10.1, 0.0],
            dx: 0.0,
            dy: 0.0,
        };
        assert!((obstacle::reward(&g, false) - (0.1 - 0.1 / 20.0)).abs() < 1e-6);
    }
}
