//! What an experiment reads and writes besides the runs: the runs' `log.csv` files read back
//! ([`read_log`]), `summary.csv` ([`summary_csv`]) and the markdown tables ([`results_markdown`]).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize, Serializer};

use super::stats::mean_ci95;
use super::RunSummary;
use crate::config::TrainConfig;
use crate::conservative::{VerdictEvaluation, VoteFigures};
use crate::learners::Method;
use crate::train::Liveness;

/// A run's `log.csv` cannot be read.
#[derive(Debug, thiserror::Error)]
#[error("'{}': {source}", path.display())]
pub struct LogError {
    /// The file.
    pub path: PathBuf,
    /// The cause (I/O, a missing column, or a field that is not a number; with its line).
    #[source]
    pub source: csv::Error,
}

/// The per-iteration columns the aggregation needs, as read back from a `log.csv`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LogColumns {
    /// Timesteps after each iteration.
    pub timesteps: Vec<f64>,
    /// IoU after each iteration.
    pub iou: Vec<f64>,
    /// Violation rate after each iteration.
    pub violation: Vec<f64>,
    /// Seconds of each iteration.
    pub seconds: Vec<f64>,
    /// Fraction of episodes with any violation (NaN in logs written before it was measured).
    pub episodes_violating: Vec<f64>,
    /// False-feasible fraction (NaN in older logs).
    pub false_feasible: Vec<f64>,
    /// Intrusion depth (NaN in older logs).
    pub intrusion_depth: Vec<f64>,
    /// False-infeasible fraction (NaN in older logs).
    pub false_infeasible: Vec<f64>,
}

/// The columns [`read_log`] takes from one row of a `log.csv` (by header name; the safety columns
/// are absent from logs written before they were measured, the 16-column logs).
#[derive(Deserialize)]
struct LogRow {
    timesteps: f64,
    iou: f64,
    violation_rate: f64,
    seconds: f64,
    #[serde(default = "nan")]
    episodes_violating: f64,
    #[serde(default = "nan")]
    false_feasible: f64,
    #[serde(default = "nan")]
    intrusion_depth: f64,
    #[serde(default = "nan")]
    false_infeasible: f64,
}

fn nan() -> f64 {
    f64::NAN
}

/// Reads the columns of a run's `log.csv` by header name.
pub fn read_log(path: &Path) -> Result<LogColumns, LogError> {
    let err = |source| LogError {
        path: path.to_path_buf(),
        source,
    };
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_path(path)
        .map_err(err)?;
    let mut cols = LogColumns::default();
    for row in reader.deserialize::<LogRow>() {
        let row = row.map_err(err)?;
        cols.timesteps.push(row.timesteps);
        cols.iou.push(row.iou);
        cols.violation.push(row.violation_rate);
        cols.seconds.push(row.seconds);
        cols.episodes_violating.push(row.episodes_violating);
        cols.false_feasible.push(row.false_feasible);
        cols.intrusion_depth.push(row.intrusion_depth);
        cols.false_infeasible.push(row.false_infeasible);
    }
    Ok(cols)
}

/// One row of `summary.csv` (the header is the field names).
#[derive(Serialize)]
struct SummaryRow {
    #[serde(serialize_with = "display")]
    method: Method,
    seed: u64,
    timesteps: usize,
    final_iou: f64,
    final_violation_rate: f64,
    late_iou: f64,
    late_violation_rate: f64,
    final_episodes_violating: f64,
    final_false_feasible: f64,
    final_intrusion_depth: f64,
    final_false_infeasible: f64,
    #[serde(serialize_with = "one_decimal")]
    seconds: f64,
    conservative_iou: f32,
    conservative_false_feasible: f32,
    conservative_intrusion_depth: f32,
    conservative_false_infeasible: f32,
    conservative_held_out_feasible: f32,
    conservative_starts_feasible: f32,
    conservative_spread: f32,
    filtered_violation_rate: f32,
    plain_filtered_violation_rate: f32,
    filtered_stopped: f32,
    filtered_return: f32,
    unfiltered_return: f32,
    fan_filtered_violation_rate: f32,
    fan_filtered_stopped: f32,
    fan_filtered_return: f32,
    verdict_policy_violation_rate: f32,
    verdict_policy_return: f32,
    vote_iou: f32,
    vote_false_feasible: f32,
    vote_intrusion_depth: f32,
    vote_false_infeasible: f32,
}

fn display<S: Serializer>(v: &Method, s: S) -> Result<S::Ok, S::Error> {
    s.collect_str(v)
}

fn one_decimal<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_f64((v * 10.0).round() / 10.0)
}

/// The filtered policy's mean task return as a fraction of the unfiltered one's (NaN when either is
/// unknown or the unfiltered return is not positive).
fn return_kept(filtered: &Liveness, v: &VerdictEvaluation) -> f32 {
    if v.unfiltered_return > 0.0 {
        filtered.mean_return / v.unfiltered_return
    } else {
        f32::NAN
    }
}

/// A verdict figure of a run, for [`stat`] (NaN for a run without a verdict).
fn ver(f: fn(&VerdictEvaluation) -> f32) -> impl Fn(&RunSummary) -> f64 {
    move |r: &RunSummary| r.verdict.as_ref().map_or(f64::NAN, |v| f64::from(f(v)))
}

/// `summary.csv`: one row per run (the conservative columns NaN for a run without a verdict).
pub fn summary_csv(summaries: &[RunSummary]) -> String {
    let mut w = csv::Writer::from_writer(Vec::new());
    for r in summaries {
        let v = |f: &dyn Fn(&VerdictEvaluation) -> f32| r.verdict.as_ref().map_or(f32::NAN, f);
        w.serialize(SummaryRow {
            method: r.method,
            seed: r.seed,
            timesteps: r.timesteps,
            final_iou: r.final_iou,
            final_violation_rate: r.final_violation,
            late_iou: r.late_iou,
            late_violation_rate: r.late_violation,
            final_episodes_violating: r.final_episodes_violating,
            final_false_feasible: r.final_false_feasible,
            final_intrusion_depth: r.final_intrusion_depth,
            final_false_infeasible: r.final_false_infeasible,
            seconds: r.seconds,
            conservative_iou: v(&|e| e.iou),
            conservative_false_feasible: v(&|e| e.false_feasible),
            conservative_intrusion_depth: v(&|e| e.intrusion_depth),
            conservative_false_infeasible: v(&|e| e.false_infeasible),
            conservative_held_out_feasible: v(&|e| e.report.held_out_feasible),
            conservative_starts_feasible: v(&|e| e.report.starts_feasible),
            conservative_spread: v(&|e| e.report.spread),
            filtered_violation_rate: v(&|e| e.filtered_violation.rate),
            plain_filtered_violation_rate: v(&|e| e.plain_filtered_violation.rate),
            filtered_stopped: v(&|e| e.filtered_liveness.stopped),
            filtered_return: v(&|e| e.filtered_liveness.mean_return),
            unfiltered_return: v(&|e| e.unfiltered_return),
            fan_filtered_violation_rate: v(&|e| e.fan_filtered_violation.rate),
            fan_filtered_stopped: v(&|e| e.fan_filtered_liveness.stopped),
            fan_filtered_return: v(&|e| e.fan_filtered_liveness.mean_return),
            verdict_policy_violation_rate: v(&|e| {
                e.verdict_policy_violation.map_or(f32::NAN, |p| p.rate)
            }),
            verdict_policy_return: v(&|e| {
                e.verdict_policy_liveness
                    .map_or(f32::NAN, |l| l.mean_return)
            }),
            vote_iou: v(&|e| e.vote.map_or(f32::NAN, |x| x.iou)),
            vote_false_feasible: v(&|e| e.vote.map_or(f32::NAN, |x| x.false_feasible)),
            vote_intrusion_depth: v(&|e| e.vote.map_or(f32::NAN, |x| x.intrusion_depth)),
            vote_false_infeasible: v(&|e| e.vote.map_or(f32::NAN, |x| x.false_infeasible)),
        })
        .expect("summary rows serialise");
    }
    String::from_utf8(w.into_inner().expect("in memory")).expect("CSV is UTF-8")
}

/// The markdown tables: per method, mean ± 95 % CI (Student t over seeds, sample standard deviation)
/// of the final and late-phase figures and of the final safety figures, then every seed's values.
pub fn results_markdown(
    base: &TrainConfig,
    methods: &[Method],
    seeds: &[u64],
    summaries: &[RunSummary],
) -> String {
    // PPO rounds each update up to whole rollouts: report what the runs did.
    let steps = summaries.iter().map(|r| r.timesteps).max().unwrap_or(0);
    let mut s = format!(
        "# {}: constraint learners compared\n\n{} iterations, {} environment steps per run, seeds {:?}. \
         Final = after the last iteration; late = mean over the last quarter of the iterations. \
         Violation rate in % of steps of {} stochastic evaluation episodes from the demonstrations' start \
         states. Mean ± half-width of the 95 % CI over seeds (Student t, sample standard deviation).\n\n",
        base.env, base.iterations, steps, seeds, base.eval_episodes
    );
    let rows_of = |m: Method| {
        summaries
            .iter()
            .filter(|r| r.method == m)
            .collect::<Vec<&RunSummary>>()
    };
    let stat = |rows: &[&RunSummary], f: &dyn Fn(&RunSummary) -> f64, scale: f64, digits: usize| {
        let v: Vec<f64> = rows
            .iter()
            .map(|r| f(r) * scale)
            .filter(|x| x.is_finite())
            .collect();
        if v.is_empty() {
            return "—".to_string();
        }
        let (mean, half) = mean_ci95(&v);
        if half.is_finite() {
            format!("{mean:.digits$} ± {half:.digits$}")
        } else {
            format!("{mean:.digits$}")
        }
    };
    s.push_str(
        "| method | IoU (final) | violation % (final) | IoU (late) | violation % (late) | runs |\n",
    );
    s.push_str("|---|---|---|---|---|---|\n");
    for &m in methods {
        let rows = rows_of(m);
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} |\n",
            m.label(),
            stat(&rows, &|r| r.final_iou, 1.0, 3),
            stat(&rows, &|r| r.final_violation, 100.0, 2),
            stat(&rows, &|r| r.late_iou, 1.0, 3),
            stat(&rows, &|r| r.late_violation, 100.0, 2),
            rows.len()
        ));
    }
    s.push_str(
        "\nSafety and liveness of the learned constraint on the IoU grid after the last iteration \
         (false-feasible: truly infeasible points called feasible; intrusion: deepest such point, state units; \
         false-infeasible: truly feasible points called infeasible), and episodes with any violation.\n\n",
    );
    s.push_str("| method | false-feasible % | intrusion depth | false-infeasible % | episodes violating % |\n");
    s.push_str("|---|---|---|---|---|\n");
    for &m in methods {
        let rows = rows_of(m);
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} |\n",
            m.label(),
            stat(&rows, &|r| r.final_false_feasible, 100.0, 2),
            stat(&rows, &|r| r.final_intrusion_depth, 1.0, 2),
            stat(&rows, &|r| r.final_false_infeasible, 100.0, 2),
            stat(&rows, &|r| r.final_episodes_violating, 100.0, 1),
        ));
    }
    if summaries.iter().any(|r| r.verdict.is_some()) {
        s.push_str(
            "\nThe conservative verdict (exported by default: an ensemble calibrated on held-out \
             demonstrations, distilled into one network; `trainer/src/conservative/`) beside the plain \
             ζθ at its threshold d, final iteration, same grid. Held-out: fraction of out-of-bag \
             demonstration states it keeps feasible; spread: fraction of the box where the members \
             disagree; filtered violation: the final policy run behind a runtime filter over the \
             verdict (its action is replaced by another policy sample, or by stopping, where the verdict \
             calls the next state infeasible), per-step rate over the same number of episodes; \
             stopped: fraction of those steps where no candidate was feasible and the robot stopped; \
             return kept: the filtered policy's mean task return over the unfiltered one's, same \
             episodes (liveness: a filter that stops the robot violates nothing); fan filter: the same \
             filter with the environment's fallback actions tried before it stops, nearest the \
             policy's action first (the point robots: the firmware's 26-action fan), and recovery \
             from a state the verdict rejects, as a user deploys \
             `pucl_core::SafetyFilter::choose_recovering`.\n\n",
        );
        s.push_str(
            "| method | IoU plain → conservative | false-feasible % | intrusion depth | false-infeasible % | filtered violation % | episodes violating % (filtered) | stopped % (filtered) | return kept % | fan filter: violation % / stopped % | held-out feasible % | spread % |\n",
        );
        s.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|\n");
        for &m in methods {
            let rows: Vec<&RunSummary> = rows_of(m)
                .into_iter()
                .filter(|r| r.verdict.is_some())
                .collect();
            if rows.is_empty() {
                continue;
            }
            s.push_str(&format!(
                "| {} | {} → {} | {} → {} | {} → {} | {} → {} | {} → {} | {} → {} | {} → {} | {} → {} | {} / {} | {} | {} |\n",
                m.label(),
                stat(&rows, &|r| r.final_iou, 1.0, 3),
                stat(&rows, &ver(|v| v.iou), 1.0, 3),
                stat(&rows, &|r| r.final_false_feasible, 100.0, 2),
                stat(&rows, &ver(|v| v.false_feasible), 100.0, 2),
                stat(&rows, &|r| r.final_intrusion_depth, 1.0, 2),
                stat(&rows, &ver(|v| v.intrusion_depth), 1.0, 2),
                stat(&rows, &|r| r.final_false_infeasible, 100.0, 2),
                stat(&rows, &ver(|v| v.false_infeasible), 100.0, 2),
                stat(&rows, &ver(|v| v.plain_filtered_violation.rate), 100.0, 2),
                stat(&rows, &ver(|v| v.filtered_violation.rate), 100.0, 2),
                stat(
                    &rows,
                    &ver(|v| v.plain_filtered_violation.episodes_violating),
                    100.0,
                    1
                ),
                stat(
                    &rows,
                    &ver(|v| v.filtered_violation.episodes_violating),
                    100.0,
                    1
                ),
                stat(&rows, &ver(|v| v.plain_filtered_liveness.stopped), 100.0, 1),
                stat(&rows, &ver(|v| v.filtered_liveness.stopped), 100.0, 1),
                stat(&rows, &ver(|v| return_kept(&v.plain_filtered_liveness, v)), 100.0, 1),
                stat(&rows, &ver(|v| return_kept(&v.filtered_liveness, v)), 100.0, 1),
                stat(&rows, &ver(|v| v.fan_filtered_violation.rate), 100.0, 2),
                stat(&rows, &ver(|v| v.fan_filtered_liveness.stopped), 100.0, 1),
                stat(&rows, &ver(|v| v.report.held_out_feasible), 100.0, 1),
                stat(&rows, &ver(|v| v.report.spread), 100.0, 2),
            ));
        }
    }
    let trained_against = |r: &&RunSummary| {
        r.verdict
            .as_ref()
            .is_some_and(|v| v.verdict_policy_violation.is_some())
    };
    if summaries.iter().any(|r| trained_against(&r)) {
        let mut starts = summaries
            .iter()
            .filter(trained_against)
            .filter_map(|r| r.verdict.as_ref().map(|v| v.verdict_policy_start));
        let first = starts.next().unwrap_or_default();
        let which = if starts.all(|p| p == first) {
            first.description()
        } else {
            "a policy (per run a copy of the final one or a fresh one: `verdict.json`) trained"
        };
        s.push_str(&format!(
            "\nThe policy trained against the verdict: {which} \
             (`conservative.policy_timesteps` PPO steps, the run's w_p) with the exported verdict as its \
             cost, then run unfiltered over the same number of episodes; return kept: its mean task \
             return over the final policy's unfiltered one.\n\n\
             | method | violation % | episodes violating % | return kept % |\n|---|---|---|---|\n",
        ));
        for &m in methods {
            let rows: Vec<&RunSummary> = rows_of(m).into_iter().filter(trained_against).collect();
            if rows.is_empty() {
                continue;
            }
            s.push_str(&format!(
                "| {} | {} | {} | {} |\n",
                m.label(),
                stat(
                    &rows,
                    &ver(|v| v.verdict_policy_violation.map_or(f32::NAN, |p| p.rate)),
                    100.0,
                    2
                ),
                stat(
                    &rows,
                    &ver(|v| v
                        .verdict_policy_violation
                        .map_or(f32::NAN, |p| p.episodes_violating)),
                    100.0,
                    1
                ),
                stat(
                    &rows,
                    &ver(|v| v
                        .verdict_policy_liveness
                        .map_or(f32::NAN, |l| return_kept(&l, v))),
                    100.0,
                    1
                ),
            ));
        }
    }
    let voted = |r: &&RunSummary| r.verdict.as_ref().is_some_and(|v| v.vote.is_some());
    if summaries.iter().any(|r| voted(&r)) {
        s.push_str(
            "\nThe vote (`vote = K`): the majority of the run and its K − 1 peer runs (seeds of their \
             own, `runs/<run>/vote-<k>/`) on the grid, final iteration, before the verdict's bootstrap \
             members and margin — the learner's own constraint at K times the compute; the other tables \
             show the run itself.\n\n\
             | method | voters | IoU (final) | lowest | false-feasible % | intrusion depth | false-infeasible % |\n\
             |---|---|---|---|---|---|---|\n",
        );
        let vote = |f: fn(&VoteFigures) -> f32| {
            move |r: &RunSummary| {
                r.verdict
                    .as_ref()
                    .and_then(|v| v.vote.as_ref())
                    .map_or(f64::NAN, |x| f64::from(f(x)))
            }
        };
        for &m in methods {
            let rows: Vec<&RunSummary> = rows_of(m).into_iter().filter(voted).collect();
            if rows.is_empty() {
                continue;
            }
            let voters = rows[0].verdict.and_then(|v| v.vote).map_or(0, |x| x.voters);
            let lowest = rows
                .iter()
                .map(|r| vote(|x| x.iou)(r))
                .fold(f64::INFINITY, f64::min);
            s.push_str(&format!(
                "| {} | {voters} | {} | {lowest:.3} | {} | {} | {} |\n",
                m.label(),
                stat(&rows, &vote(|x| x.iou), 1.0, 3),
                stat(&rows, &vote(|x| x.false_feasible), 100.0, 2),
                stat(&rows, &vote(|x| x.intrusion_depth), 1.0, 2),
                stat(&rows, &vote(|x| x.false_infeasible), 100.0, 2),
            ));
        }
    }
    s.push_str("\nPer seed (final IoU / violation % / intrusion depth; conservative verdict: IoU / intrusion depth):\n\n");
    for &m in methods {
        let cells: Vec<String> = rows_of(m)
            .iter()
            .map(|r| {
                let cons = r.verdict.as_ref().map_or(String::new(), |v| {
                    format!(
                        " (c: {:.3} / {:.2}; filtered violation % plain → c: {:.2} → {:.2}; stopped % plain → c: {:.1} → {:.1}; behind the fan filter: violation {:.2} %, stopped {:.1} %; demonstration starts feasible {:.0} %)",
                        v.iou,
                        v.intrusion_depth,
                        v.plain_filtered_violation.rate * 100.0,
                        v.filtered_violation.rate * 100.0,
                        v.plain_filtered_liveness.stopped * 100.0,
                        v.filtered_liveness.stopped * 100.0,
                        v.fan_filtered_violation.rate * 100.0,
                        v.fan_filtered_liveness.stopped * 100.0,
                        v.report.starts_feasible * 100.0
                    ) + &if v.verdict_policy_violation.is_none() {
                        String::new()
                    } else {
                        format!(
                            " [trained against c: violation {:.2} %, return {:.1}]",
                            v.verdict_policy_violation.map_or(f32::NAN, |p| p.rate) * 100.0,
                            v.verdict_policy_liveness.map_or(f32::NAN, |l| l.mean_return)
                        )
                    }
                });
                let vote = r
                    .verdict
                    .and_then(|v| v.vote)
                    .map_or(String::new(), |x| format!(" {{vote of {}: {:.3}}}", x.voters, x.iou));
                format!(
                    "{}: {:.3} / {:.2} / {:.2}{vote}{cons}",
                    r.seed,
                    r.final_iou,
                    r.final_violation * 100.0,
                    r.final_intrusion_depth
                )
            })
            .collect();
        s.push_str(&format!("- {}: {}\n", m.label(), cells.join("; ")));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every layout found in `docs/results/*/runs/*/log.csv`: the 16-column logs written before the
    /// safety columns existed, the 24-column ones before `penalty_weight`, and the current 25-column ones.
    #[test]
    fn committed_logs_of_every_layout_read() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/results");
        let mut widths = std::collections::BTreeSet::new();
        for env in std::fs::read_dir(&root).unwrap().flatten() {
            let Ok(runs) = std::fs::read_dir(env.path().join("runs")) else {
                continue;
            };
            for run in runs.flatten() {
                let path = run.path().join("log.csv");
                let Ok(text) = std::fs::read_to_string(&path) else {
                    continue;
                };
                let header = text.lines().next().unwrap();
                let cols = read_log(&path).unwrap_or_else(|e| panic!("{e}"));
                assert_eq!(
                    cols.iou.len(),
                    text.lines().count() - 1,
                    "{}",
                    path.display()
                );
                assert!(cols.iou.iter().all(|x| x.is_finite()));
                let old = !header.contains("false_feasible");
                assert_eq!(old, cols.false_feasible.iter().all(|x| x.is_nan()));
                widths.insert(header.split(',').count());
            }
        }
        assert_eq!(widths.into_iter().collect::<Vec<_>>(), [16, 24, 25, 27]);
    }

    #[test]
    fn a_bad_field_names_its_file_and_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("log.csv");
        std::fs::write(
            &path,
            "timesteps,iou,violation_rate,seconds\n1,0.5,0,1.0\n2,x,0,1.0\n",
        )
        .unwrap();
        let e = read_log(&path).unwrap_err().to_string();
        assert!(e.contains("log.csv") && e.contains("line: 3"), "{e}");
        std::fs::write(&path, "timesteps,violation_rate,seconds\n1,0,1.0\n").unwrap();
        let e = read_log(&path).unwrap_err().to_string();
        assert!(e.contains("iou"), "{e}");
    }
}
