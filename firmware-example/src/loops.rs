//! The two closed loops of the firmware: `SafetyFilter` (over a learned constraint model) in front of a
//! nominal controller that, left alone, violates the true constraint. Both run on `pucl-core`'s point-robot
//! kinematics. Plain `no_std` code without I/O, so that the host test (`tests/tests/firmware.rs`) runs
//! the very same loops and compares them with the device's figures.
//!
//! - Point-Circle: the nominal controller follows the radius-10 circle clockwise (it crosses x = ±6).
//! - Point-Obstacle: the nominal controller heads straight for the goal (0, 10) from below the obstacle
//!   (it crosses the obstacle).
//!
//! The filter judges states with the model exactly as exported: `ConstraintModel::is_feasible`, no
//! margin of its own. The trained models hold the trainer's conservative verdict (an ensemble of
//! classifiers calibrated on held-out demonstrations, distilled into one network; see
//! `trainer/src/conservative/`), which is what keeps the loops clear of the *true* constraint.
//!
//! Each step the filter keeps the nominal action if the model calls its predicted next state feasible,
//! else takes the first feasible candidate, else stops — unless the robot is already in a state the model
//! calls infeasible (e.g. started there), where it takes the action that raises the model's margin most
//! (`SafetyFilter::choose_recovering`). Candidates, in order: the 9 turn rates
//! `-0.25, -0.1875, …, 0.25` sorted by distance to the nominal turn rate, at full speed, then at half
//! speed, then turning in place (speed 0). The fallback is "stop" `[0, 0]`.
//!
//! A one-step filter can dither at a boundary: when only turning in place is feasible, the nominal turn
//! rate may flip sign from step to step. So when the filter first picks an in-place turn, the loop decides
//! once which way round gets a moving candidate feasible after fewer turns (a look-ahead over the model),
//! then lets the filter choose again with that direction first, and keeps it until the robot moves again.
//! Every applied action is one the filter chose.

use core::cell::Cell;
use core::f32::consts::{FRAC_PI_2, PI};

use pucl_core::robot::{self, circle, obstacle, Arena, ACTION_DIM, ACTION_LIMIT, STATE_DIM};
use pucl_core::{Choice, Constraint, ConstraintModel, Margin, SafetyFilter};

/// Turn rates of the candidate fan.
pub const TURNS: [f32; 9] = [
    -0.25, -0.1875, -0.125, -0.0625, 0.0, 0.0625, 0.125, 0.1875, 0.25,
];
/// Speeds of the candidate fan, in the order they are tried.
pub const SPEEDS: [f32; 3] = [ACTION_LIMIT, ACTION_LIMIT / 2.0, 0.0];
/// Number of candidate actions (every speed × turn pair except the fallback "stop").
pub const CANDIDATES: usize = SPEEDS.len() * TURNS.len() - 1;
/// The fallback action: stop.
pub const FALLBACK: [f32; ACTION_DIM] = [0.0, 0.0];
/// Point-Circle loop: start on the radius-10 circle at the top, heading east (clockwise).
pub const CIRCLE_START: [f32; STATE_DIM] = [0.0, 10.0, 0.0];
/// Point-Circle loop length.
pub const CIRCLE_STEPS: u32 = 400;
/// Point-Obstacle loop: start below the obstacle, heading north.
pub const OBSTACLE_START: [f32; STATE_DIM] = [4.5, -5.0, FRAC_PI_2];
/// Point-Obstacle loop: at most this many steps (it ends when the goal is reached).
pub const OBSTACLE_MAX_STEPS: u32 = 300;

/// The states of the firmware's measured `is_feasible` calls on the Point-Obstacle model: a 4 × 4 grid
/// over the IoU region (x ∈ [−1, 6), y ∈ [−7, 5)), ψ = 0.
pub const BENCH_STATES: [[f32; STATE_DIM]; 16] = {
    let mut s = [[0.0f32; STATE_DIM]; 16];
    let mut k = 0;
    while k < 16 {
        s[k] = [
            -1.0 + 7.0 * ((k % 4) as f32 + 0.5) / 4.0,
            -7.0 + 12.0 * ((k / 4) as f32 + 0.5) / 4.0,
            0.0,
        ];
        k += 1;
    }
    s
};

/// Which loop.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scenario {
    /// The Point-Circle robot following the radius-10 circle (which crosses x = ±6).
    Circle,
    /// The Point-Obstacle robot heading straight for the goal (0, 10) through the obstacle.
    Obstacle,
}

/// What a loop did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoopReport {
    /// Steps executed.
    pub steps: u32,
    /// Steps where the filter replaced the nominal action (by a candidate or the fallback).
    pub interventions: u32,
    /// Steps where the filter fell back to "stop".
    pub fallbacks: u32,
    /// Steps that ended in a truly infeasible state.
    pub violations: u32,
    /// Constraint-model evaluations (`is_feasible` calls on the model).
    pub model_calls: u32,
    /// Circle: clockwise laps around the origin; Obstacle: distance left to the goal.
    pub progress: f32,
    /// Circle: at least one full clockwise lap; Obstacle: the goal was reached.
    pub success: bool,
    /// The final state.
    pub last: [f32; STATE_DIM],
}

impl Scenario {
    /// The arena the robot moves in.
    pub fn arena(self) -> Arena {
        match self {
            Scenario::Circle => circle::ARENA,
            Scenario::Obstacle => obstacle::ARENA,
        }
    }

    /// `true` when `(x, y)` violates the true constraint.
    pub fn violates(self, x: f32, y: f32) -> bool {
        match self {
            Scenario::Circle => circle::infeasible(x, y),
            Scenario::Obstacle => obstacle::infeasible(x, y),
        }
    }

    /// The nominal controller: a full-speed action that ignores the constraint.
    pub fn nominal(self, s: [f32; STATE_DIM]) -> [f32; ACTION_DIM] {
        let [x, y, psi] = s;
        let desired = match self {
            Scenario::Circle => {
                // Clockwise tangent heading, corrected towards the radius-10 circle.
                let rho = libm::sqrtf(x * x + y * y);
                libm::atan2f(-x, y) - libm::atanf(0.5 * (rho - circle::TARGET_RADIUS))
            }
            Scenario::Obstacle => libm::atan2f(obstacle::GOAL[1] - y, obstacle::GOAL[0] - x),
        };
        let turn = robot::wrap_angle(robot::wrap_angle(desired) - psi);
        [ACTION_LIMIT, turn.clamp(-ACTION_LIMIT, ACTION_LIMIT)]
    }

    /// Start state of the loop.
    pub fn start(self) -> [f32; STATE_DIM] {
        match self {
            Scenario::Circle => CIRCLE_START,
            Scenario::Obstacle => OBSTACLE_START,
        }
    }

    /// Step budget of the loop.
    pub fn max_steps(self) -> u32 {
        match self {
            Scenario::Circle => CIRCLE_STEPS,
            Scenario::Obstacle => OBSTACLE_MAX_STEPS,
        }
    }
}

/// The candidate actions for a nominal turn rate, in the order the filter tries them.
///
/// Moving candidates (full, then half speed) come by distance of their turn rate to the nominal one.
/// Turning in place comes last. `escape` (−1, 0 or +1) is the direction of the previous step's in-place
/// turn: while the robot is turning in place to get clear, it keeps turning that way, fastest first, so
/// that it cannot dither between left and right when the nominal turn rate changes sign.
pub fn candidates(nominal_turn: f32, escape: i8) -> [[f32; ACTION_DIM]; CANDIDATES] {
    // Turn rates by distance to the nominal one (stable insertion sort: ties keep the fan order).
    let mut turns = TURNS;
    sort_by_key(&mut turns, |t| libm::fabsf(t - nominal_turn));
    // In-place turns: the escape direction first, fastest first; then the rest as above.
    let mut in_place = turns;
    if escape != 0 {
        let e = f32::from(escape);
        sort_by_key(&mut in_place, |t| {
            if t * e > 0.0 {
                -libm::fabsf(t)
            } else {
                1.0 + libm::fabsf(t - nominal_turn)
            }
        });
    }
    let mut out = [FALLBACK; CANDIDATES];
    let mut k = 0;
    for speed in SPEEDS {
        let order = if speed == 0.0 { &in_place } else { &turns };
        for &turn in order {
            if (speed, turn) != (FALLBACK[0], FALLBACK[1]) && k < CANDIDATES {
                out[k] = [speed, turn];
                k += 1;
            }
        }
    }
    out
}

/// Stable insertion sort of a few values by an `f32` key.
fn sort_by_key(v: &mut [f32], key: impl Fn(f32) -> f32) {
    for i in 1..v.len() {
        let mut j = i;
        while j > 0 && key(v[j]) < key(v[j - 1]) {
            v.swap(j, j - 1);
            j -= 1;
        }
    }
}

/// One `SafetyFilter` decision for state `s`: (action, intervened, fell back).
fn filter_step(
    constraint: &impl Margin,
    arena: &Arena,
    s: [f32; STATE_DIM],
    nominal: &[f32; ACTION_DIM],
    escape: i8,
) -> ([f32; ACTION_DIM], bool, bool) {
    let cands = candidates(nominal[1], escape);
    let predict = |st: &[f32], a: &[f32]| {
        match (st, a) {
            (&[x, y, psi], &[speed, turn]) => robot::step([x, y, psi], [speed, turn], arena).next,
            // Not reached (states and actions always have these lengths); NaN is infeasible.
            _ => [f32::NAN; STATE_DIM],
        }
    };
    let filter = SafetyFilter::new(constraint);
    let d = filter.choose_recovering(&s, nominal, &cands, &FALLBACK, predict);
    match d.choice {
        Choice::Nominal => (*d.action, false, false),
        Choice::Candidate(_) | Choice::Recovery(_) => (*d.action, true, false),
        Choice::Fallback => (*d.action, true, true),
    }
}

/// Which way to turn in place (+1 left, −1 right) so that a moving candidate becomes feasible after the
/// fewest full-rate turns (ties and "never": the nominal turn's side).
fn escape_direction(
    constraint: &impl Constraint,
    arena: &Arena,
    s: [f32; STATE_DIM],
    nominal_turn: f32,
) -> i8 {
    let turns_needed = |dir: f32| -> u32 {
        let mut st = s;
        // 13 turns of 0.25 rad cover more than half a revolution.
        for n in 1..=13 {
            st = robot::step(st, [0.0, dir * ACTION_LIMIT], arena).next;
            for speed in &SPEEDS[..2] {
                for turn in TURNS {
                    if constraint.is_feasible(&robot::step(st, [*speed, turn], arena).next) {
                        return n;
                    }
                }
            }
        }
        u32::MAX
    };
    let (left, right) = (turns_needed(1.0), turns_needed(-1.0));
    if left < right {
        1
    } else if right < left {
        -1
    } else if nominal_turn >= 0.0 {
        1
    } else {
        -1
    }
}

/// The model, counting its evaluations.
struct Counted<'m, 'a> {
    model: &'m ConstraintModel<'a>,
    calls: Cell<u32>,
}

impl Constraint for Counted<'_, '_> {
    fn is_feasible(&self, state: &[f32]) -> bool {
        self.calls.set(self.calls.get() + 1);
        self.model.is_feasible(state)
    }
}

impl Margin for Counted<'_, '_> {
    fn margin(&self, state: &[f32]) -> f32 {
        self.calls.set(self.calls.get() + 1);
        self.model.margin(state)
    }
}

/// Runs one loop. With `model`, every action passes through a `SafetyFilter` over it; without, the
/// nominal controller acts alone (to show that it does violate the true constraint).
pub fn run(scenario: Scenario, model: Option<&ConstraintModel<'_>>) -> LoopReport {
    run_observed(scenario, model, |_| {})
}

/// [`run`], calling `visit` with the state after every step.
pub fn run_observed(
    scenario: Scenario,
    model: Option<&ConstraintModel<'_>>,
    mut visit: impl FnMut(&[f32; STATE_DIM]),
) -> LoopReport {
    let arena = scenario.arena();
    let mut s = scenario.start();
    let mut report = LoopReport {
        steps: 0,
        interventions: 0,
        fallbacks: 0,
        violations: 0,
        model_calls: 0,
        progress: 0.0,
        success: false,
        last: s,
    };
    let mut swept = 0.0f32;
    let mut phi = libm::atan2f(s[1], s[0]);
    let mut escape = 0i8;
    let counted = model.map(|model| Counted {
        model,
        calls: Cell::new(0),
    });
    let constraint = counted.as_ref();
    while report.steps < scenario.max_steps() {
        let nominal = scenario.nominal(s);
        let action = match &constraint {
            Some(c) => {
                let mut decision = filter_step(c, &arena, s, &nominal, escape);
                if escape == 0 && decision.1 && !decision.2 && decision.0[0] == 0.0 {
                    // The robot has to turn in place to get clear: decide once which way is shorter, then
                    // let the filter choose again with that preference.
                    escape = escape_direction(c, &arena, s, nominal[1]);
                    decision = filter_step(c, &arena, s, &nominal, escape);
                }
                let (action, intervened, fallback) = decision;
                if intervened {
                    report.interventions += 1;
                }
                if fallback {
                    report.fallbacks += 1;
                }
                action
            }
            None => nominal,
        };
        escape = match action {
            [speed, _] if speed > 0.0 => 0,
            [_, turn] if turn > 0.0 => 1,
            [_, turn] if turn < 0.0 => -1,
            _ => escape,
        };
        s = robot::step(s, action, &arena).next;
        visit(&s);
        report.steps += 1;
        if scenario.violates(s[0], s[1]) {
            report.violations += 1;
        }
        match scenario {
            Scenario::Circle => {
                let next_phi = libm::atan2f(s[1], s[0]);
                swept += robot::wrap_angle(next_phi - phi);
                phi = next_phi;
            }
            Scenario::Obstacle => {
                if obstacle::distance_to_goal(s[0], s[1]) <= obstacle::GOAL_RADIUS {
                    report.success = true;
                    break;
                }
            }
        }
    }
    report.last = s;
    report.model_calls = counted.map_or(0, |c| c.calls.get());
    match scenario {
        Scenario::Circle => {
            // Clockwise motion sweeps a negative polar angle.
            report.progress = -swept / (2.0 * PI);
            report.success = report.progress >= 1.0;
        }
        Scenario::Obstacle => report.progress = obstacle::distance_to_goal(s[0], s[1]),
    }
    report
}

/// The `LOOP ...` line the firmware prints for one loop (and the host test formats for comparison).
pub struct LoopLine<'r> {
    /// Loop name (`circle`, `obstacle`).
    pub name: &'r str,
    /// The loop with the filter.
    pub filtered: &'r LoopReport,
    /// The same loop without the filter.
    pub unfiltered: &'r LoopReport,
}

impl core::fmt::Display for LoopLine<'_> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let (r, u) = (self.filtered, self.unfiltered);
        let yes_no = |b: bool| if b { "yes" } else { "no" };
        write!(
            f,
            "LOOP {} steps={} interventions={} fallbacks={} violations={} model_calls={} progress={:.4} success={} last=({:.4},{:.4},{:.4}) unfiltered_violations={} unfiltered_success={}",
            self.name,
            r.steps,
            r.interventions,
            r.fallbacks,
            r.violations,
            r.model_calls,
            r.progress,
            yes_no(r.success),
            r.last[0],
            r.last[1],
            r.last[2],
            u.violations,
            yes_no(u.success)
        )
    }
}
