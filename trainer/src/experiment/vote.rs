//! A majority vote of independent runs, measured on the IoU grid (`pucl experiment --vote K`).
//!
//! The experiment's seeds are split into `K` blocks of equal length; vote `i` combines the `i`-th run
//! of every block (seeds `s`, `s + n/K`, … for `n` seeds), each one's final ζθ from its checkpoint. A
//! grid point is infeasible where more than half of the `K` runs call it so (ζ ≤ d). The runs are
//! independent runs of the whole loop (their own seeds), not bootstrap copies. Evaluation only: the
//! vote reads the true constraint through the grid's metrics, and nothing is exported. (A run's own
//! vote, with peers trained beside it and exported through the conservative verdict, is
//! `crate::vote`: `--set vote=K`.)

use std::path::Path;

use super::{mean_ci95, run_dir, ExperimentError};
use crate::config::TrainConfig;
use crate::demos::Demonstrations;
use crate::env::Environment;
use crate::learners::Method;
use crate::train::{predicted_infeasible, Trainer};

/// One vote: its runs' seeds and IoUs, and the vote's grid figures.
#[derive(Clone, Debug, PartialEq)]
pub struct Vote {
    /// The learner.
    pub method: Method,
    /// The voting runs' seeds, in block order.
    pub seeds: Vec<u64>,
    /// Each voting run's own final IoU, in the same order.
    pub run_iou: Vec<f32>,
    /// IoU of the vote.
    pub iou: f32,
    /// Truly infeasible grid points the vote calls feasible (fraction).
    pub false_feasible: f32,
    /// The vote's deepest intrusion into the true infeasible set (state units).
    pub intrusion_depth: f32,
    /// Truly feasible grid points the vote calls infeasible (fraction).
    pub false_infeasible: f32,
}

/// Checks that votes of `k` runs split `seeds` seeds into whole blocks (before anything runs, and
/// again in [`votes`]).
pub fn check_vote_blocks(k: usize, seeds: usize) -> Result<(), ExperimentError> {
    if k == 0 || !seeds.is_multiple_of(k) {
        return Err(ExperimentError::VoteBlocks { k, seeds });
    }
    Ok(())
}

/// Infeasible where more than half of `masks` say so (all of the same length).
pub fn majority(masks: &[&[bool]]) -> Vec<bool> {
    let n = masks.first().map_or(0, |m| m.len());
    (0..n)
        .map(|i| 2 * masks.iter().filter(|m| m[i]).count() > masks.len())
        .collect()
}

/// The votes of every method over `seeds` split into `k` blocks, from the runs' final checkpoints
/// under `out`. Fails when `k` does not divide the number of seeds, when the environment has no
/// grid, or when a run has no checkpoint.
pub fn votes(
    out: &Path,
    env: &dyn Environment,
    demos: &Demonstrations,
    methods: &[Method],
    seeds: &[u64],
    k: usize,
) -> Result<Vec<Vote>, ExperimentError> {
    check_vote_blocks(k, seeds.len())?;
    let grid = env
        .grid()
        .ok_or_else(|| ExperimentError::NoGrid(env.name().into()))?;
    let per_block = seeds.len() / k;
    let mut all = Vec::new();
    for &m in methods {
        let masks: Vec<Vec<bool>> = seeds
            .iter()
            .map(|&s| {
                let dir = run_dir(out, m, s);
                let t = Trainer::resume(&dir, env, demos.clone()).map_err(|source| {
                    ExperimentError::Run {
                        method: m,
                        seed: s,
                        source,
                    }
                })?;
                Ok(predicted_infeasible(&grid, &t.state.zeta, t.state.d))
            })
            .collect::<Result<_, ExperimentError>>()?;
        for i in 0..per_block {
            let members: Vec<usize> = (0..k).map(|b| b * per_block + i).collect();
            let vote = majority(&members.iter().map(|&j| &masks[j][..]).collect::<Vec<_>>());
            let safety = grid.safety(&vote);
            all.push(Vote {
                method: m,
                seeds: members.iter().map(|&j| seeds[j]).collect(),
                run_iou: members.iter().map(|&j| grid.iou(&masks[j])).collect(),
                iou: grid.iou(&vote),
                false_feasible: safety.false_feasible,
                intrusion_depth: safety.intrusion_depth,
                false_infeasible: safety.false_infeasible,
            });
        }
    }
    Ok(all)
}

/// The votes as markdown: per method mean ± 95 % CI over the votes (Student t, sample std) and
/// every vote with its runs' own IoUs.
pub fn votes_markdown(base: &TrainConfig, votes: &[Vote]) -> String {
    let mut s = format!(
        "# {}: majority votes of independent runs (final iteration, IoU grid)\n\n\
         | method | votes | IoU | lowest | false-feasible % | intrusion | false-infeasible % |\n\
         |---|---|---|---|---|---|---|\n",
        base.env
    );
    let mut methods: Vec<Method> = votes.iter().map(|v| v.method).collect();
    methods.dedup();
    let ci = |v: Vec<f64>, digits: usize| {
        let (m, h) = mean_ci95(&v);
        format!("{m:.digits$} ± {h:.digits$}")
    };
    for &m in &methods {
        let vs: Vec<&Vote> = votes.iter().filter(|v| v.method == m).collect();
        let col = |f: &dyn Fn(&Vote) -> f32| vs.iter().map(|v| f(v) as f64).collect::<Vec<_>>();
        let lowest = vs.iter().map(|v| v.iou).fold(f32::INFINITY, f32::min);
        s += &format!(
            "| {} | {} | {} | {lowest:.3} | {} | {} | {} |\n",
            m.label(),
            vs.len(),
            ci(col(&|v| v.iou), 3),
            ci(col(&|v| 100.0 * v.false_feasible), 2),
            ci(col(&|v| v.intrusion_depth), 2),
            ci(col(&|v| 100.0 * v.false_infeasible), 2),
        );
    }
    s += "\nPer vote (seeds: their own final IoU → the vote's):\n\n";
    for v in votes {
        let runs: Vec<String> = v
            .seeds
            .iter()
            .zip(&v.run_iou)
            .map(|(s, i)| format!("{s}: {i:.3}"))
            .collect();
        s += &format!("- {}: {} → {:.3}\n", v.method, runs.join(", "), v.iou);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::majority;

    #[test]
    fn majority_is_more_than_half() {
        let a = vec![true, true, false, false];
        let b = vec![true, false, true, false];
        let c = vec![false, true, true, false];
        assert_eq!(majority(&[&a, &b, &c]), vec![true, true, true, false]);
        // A tie is not a majority.
        assert_eq!(majority(&[&a, &b]), vec![true, false, false, false]);
        assert_eq!(majority(&[&a]), a);
        assert!(majority(&[]).is_empty());
    }
}
