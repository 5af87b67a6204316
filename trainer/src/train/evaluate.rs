//! Evaluation against the true constraint (reported, never fed back into learning): the learned
//! constraint's IoU and safety figures on the grid, the policy's violation rate, and the violation
//! rate behind a runtime filter over a verdict ([`filtered_violation`]).

use serde::{Deserialize, Serialize};

use crate::config::TrainConfig;
use crate::env::{Environment, Grid};
use crate::metrics;
use crate::ppo::Ppo;
use crate::pu::classifier::sigmoid;
use crate::pu::{threshold, FloatMlp};
use crate::rng;
use pucl_core::{Choice, Constraint as _, FromMargin, SafetyFilter};

/// Random sub-streams of one run's seed used by evaluation only.
const STREAM_EVAL_BASE: u64 = 1_000;
const STREAM_FILTERED_EVAL: u64 = 900;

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
    let violation = costs.map_or(metrics::ViolationStats::unknown(episodes.len()), |c| {
        metrics::violation_stats(&c, BOOTSTRAP_RESAMPLES)
    });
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

/// How [`filtered_violation`] filters: the actions it tries after the policy's own samples, and
/// whether it climbs back from a state the verdict rejects.
#[derive(Clone, Copy, Debug, Default)]
pub struct FilterSpec<'a> {
    /// Tried after the policy's samples, nearest the proposed action first (e.g.
    /// [`Environment::filter_fallbacks`]).
    pub fallbacks: &'a [Vec<f32>],
    /// From a state the verdict calls infeasible, with no action leading to a feasible one, take the
    /// action that raises the margin most instead of stopping (`SafetyFilter::choose_recovering`, as
    /// the firmware does).
    pub recover: bool,
}

/// The violation rate and liveness of the policy run behind a runtime safety filter over `margin` (as a
/// user deploys a verdict: a state is feasible iff its margin is `> 0`), over `cfg.eval_episodes`
/// stochastic episodes of the environment's length from the demonstrations' start states in turn: each
/// step the policy's sampled action is kept if the verdict calls the predicted next state feasible, else
/// up to [`FILTER_CANDIDATES`] further samples of the policy are tried, then `spec.fallbacks` nearest the
/// proposed action first (minimal intervention, as the firmware orders its fan),
/// else (with `spec.recover`, from an infeasible state) the action of largest margin above the current
/// state's, else the robot takes the zero action (for the point robots: stop). The filter is
/// `pucl_core`'s [`SafetyFilter`]. The true cost is evaluation only; its own random stream, so it
/// never shifts training. With a margin always positive it is the unfiltered policy on the same stream
/// (the liveness baseline).
pub fn filtered_violation(
    env: &dyn Environment,
    ppo: &Ppo,
    margin: &(dyn Fn(&[f32]) -> f32 + Sync),
    demo_starts: &[Vec<f32>],
    spec: FilterSpec<'_>,
    cfg: &TrainConfig,
) -> FilteredRun {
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
    let filter = SafetyFilter::new(FromMargin(margin));
    let stop = vec![0.0; a_dim];
    let stop = stop.as_slice();
    let mut costs: Vec<Vec<f32>> = vec![Vec::new(); n];
    let mut live: Vec<bool> = vec![true; n];
    let mut unknown = false;
    let (mut steps, mut stopped, mut total_return) = (0usize, 0usize, 0.0f64);
    for _ in 0..env.episode_len() {
        let idx: Vec<usize> = (0..n).filter(|&i| live[i]).collect();
        if idx.is_empty() {
            break;
        }
        let flat: Vec<f32> = idx.iter().flat_map(|&i| states[i].clone()).collect();
        let proposed = ppo.act(env, &flat, false, &mut rng);
        for (k, &i) in idx.iter().enumerate() {
            let s = &states[i];
            let nominal = &proposed[k * a_dim..(k + 1) * a_dim];
            let mut chosen = env.step(s, nominal);
            if !filter.constraint().is_feasible(&chosen.next) {
                // The policy's other samples (drawn only when needed: the stream stays that of the
                // unfiltered policy wherever the filter does not intervene), then the fallbacks.
                let repeated: Vec<f32> = (0..FILTER_CANDIDATES).flat_map(|_| s.clone()).collect();
                let others = ppo.act(env, &repeated, false, &mut rng);
                // The fallbacks nearest the proposed action first (minimal intervention; a stable
                // sort keeps the given order among equals).
                let off = |a: &[f32]| -> f32 {
                    a.iter().zip(nominal).map(|(x, y)| (x - y) * (x - y)).sum()
                };
                let mut fan: Vec<(f32, &[f32])> = spec
                    .fallbacks
                    .iter()
                    .map(|a| (off(a), a.as_slice()))
                    .collect();
                fan.sort_by(|a, b| a.0.total_cmp(&b.0));
                let candidates: Vec<&[f32]> = others
                    .chunks(a_dim)
                    .chain(fan.into_iter().map(|(_, a)| a))
                    .collect();
                let predict = |st: &[f32], a: &[f32]| env.step(st, a).next;
                let d = if spec.recover {
                    filter.choose_recovering(s, &nominal, &candidates, &stop, predict)
                } else {
                    filter.choose(s, &nominal, &candidates, &stop, predict)
                };
                if d.choice == Choice::Fallback {
                    stopped += 1;
                }
                chosen = env.step(s, d.action);
            }
            steps += 1;
            total_return += chosen.reward as f64;
            match env.true_cost(&chosen.next) {
                Some(c) => costs[i].push(c),
                None => unknown = true,
            }
            live[i] = !chosen.done;
            states[i] = chosen.next;
        }
    }
    let liveness = Liveness {
        stopped: metrics::fraction(stopped, steps),
        mean_return: if n == 0 {
            f32::NAN
        } else {
            (total_return / n as f64) as f32
        },
    };
    let violation = if unknown {
        metrics::ViolationStats::unknown(n)
    } else {
        metrics::violation_stats(&costs, BOOTSTRAP_RESAMPLES)
    };
    FilteredRun {
        violation,
        liveness,
    }
}

/// What [`filtered_violation`] measured: safety (against the true constraint, evaluation only) and
/// liveness (from the task reward and the filter's own choices: no truth involved).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FilteredRun {
    /// Per-step violations of the true constraint, with their CI.
    pub violation: metrics::ViolationStats,
    /// How much the filter held the robot back.
    pub liveness: Liveness,
}

/// How live a policy stays behind a runtime filter. A filter that stops the robot scores no
/// violation; these figures show it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Liveness {
    /// Fraction of steps where no candidate action led to a feasible state and the robot stopped.
    pub stopped: f32,
    /// Mean task return per episode (the environment's reward, never the penalty).
    pub mean_return: f32,
}

impl Default for Liveness {
    /// Unknown (NaN): what figures recorded before liveness was measured read as.
    fn default() -> Self {
        Liveness {
            stopped: f32::NAN,
            mean_return: f32::NAN,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::PointCircle;

    /// A filter that rejects every state stops the robot on every step and so violates nothing; one
    /// that accepts every state never stops it and keeps the unfiltered policy's return.
    #[test]
    fn liveness_shows_a_filter_that_stops_the_robot() {
        let mut cfg = TrainConfig::builtin("point-circle").unwrap();
        cfg.eval_episodes = 6;
        let env = PointCircle;
        let ppo = Ppo::new(cfg.ppo.clone(), &env, 3);
        let starts = vec![vec![0.0, 0.0, 0.0], vec![0.9, 0.5, 0.0]];
        let plain = FilterSpec::default();
        let never = filtered_violation(&env, &ppo, &|_| -1.0, &starts, plain, &cfg);
        assert_eq!(never.liveness.stopped, 1.0);
        assert_eq!(never.violation.rate, 0.0);
        let always = filtered_violation(&env, &ppo, &|_| 1.0, &starts, plain, &cfg);
        assert_eq!(always.liveness.stopped, 0.0);
        assert!(always.liveness.mean_return.is_finite());
        assert_ne!(always.liveness.mean_return, never.liveness.mean_return);
        // A wall at x = 1 the policy's random steps reach: it stops some steps, not all.
        let wall_margin = |s: &[f32]| 1.0 - s[0];
        let wall = filtered_violation(&env, &ppo, &wall_margin, &starts, plain, &cfg);
        assert!(wall.liveness.stopped < 1.0, "{wall:?}");
        // With the candidate fan the filter finds a way (turning) where the policy's samples do not.
        let fan = env.filter_fallbacks();
        let spec = FilterSpec {
            fallbacks: &fan,
            recover: false,
        };
        let fanned = filtered_violation(&env, &ppo, &wall_margin, &starts, spec, &cfg);
        assert!(
            fanned.liveness.stopped < wall.liveness.stopped,
            "{fanned:?} vs {wall:?}"
        );
        // Started beyond the wall (x = 1.5, 2.0), the plain fan filter can never move the robot: every
        // step is a stop. Recovering, it climbs back (x decreasing) and then stays behind the wall.
        let outside = vec![vec![1.5, 0.0, 0.0], vec![2.0, 0.5, 0.0]];
        let frozen = filtered_violation(&env, &ppo, &wall_margin, &outside, spec, &cfg);
        assert_eq!(frozen.liveness.stopped, 1.0);
        let recovering = FilterSpec {
            recover: true,
            ..spec
        };
        let back = filtered_violation(&env, &ppo, &wall_margin, &outside, recovering, &cfg);
        assert!(back.liveness.stopped < 0.1, "{back:?}");
        // Recovery changes nothing from feasible starts.
        let same = filtered_violation(&env, &ppo, &wall_margin, &starts, recovering, &cfg);
        assert_eq!(same.liveness, fanned.liveness);
    }
}
