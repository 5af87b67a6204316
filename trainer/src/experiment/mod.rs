//! `pucl experiment`: several constraint learners × several seeds on one environment, each run with
//! the same policy learner, configuration and budget, in parallel.
//!
//! Files under the output folder:
//! - `runs/<method>-seed<seed>/log.csv` and `config.toml`: every run's per-iteration log and exact
//!   configuration (a run whose finished log and configuration are already there is reused);
//! - `summary.csv`: one row per run with its final and late-phase figures;
//! - `results.md`: the table of those figures, mean ± std over seeds per method;
//! - `iou.png`, `violation.png`: curves over timesteps, mean ± std over seeds, one line per method;
//! - `snapshots/<method>-iter<k>.png`: the learned constraint of the first seed at a few iterations
//!   (the paper's forgetting figure).
//!
//! The table and curves are computed from the per-run `log.csv` files ([`aggregate`]), so they can
//! be regenerated from the CSVs alone and always match them.
//!
//! - `votes.md` (with `--vote K`): majority votes of `K` independent runs on the IoU grid ([`vote`]).
//!
//! This file runs the experiment; [`stats`] holds the statistics over seeds, [`report`] the CSV and
//! markdown files, [`vote`] the votes.

use std::fs;
use std::path::{Path, PathBuf};
use std::time::Instant;

mod report;
mod stats;
mod vote;

pub use report::{read_log, results_markdown, summary_csv, LogColumns, LogError};
pub use stats::{mean_ci95, mean_std};
pub use vote::{check_vote_blocks, majority, votes, votes_markdown, Vote};

use crate::atomic::{write_atomic, WriteError};
use crate::config::TrainConfig;
use crate::conservative::{self, VerdictError, VerdictEvaluation};
use crate::demos::{DemoError, Demonstrations};
use crate::env::{by_name, EnvError};
use crate::job::{constraint_plot, create_dir, read_demos_text, JobError, VERDICT_FILE};
use crate::learners::Method;
use crate::plot::{self, PlotError, Series};
use crate::train::{log_csv, TrainError, Trainer};
use crate::vote::{train_peers, PeerError};

/// What went wrong in an experiment; one line each, naming the file or the run.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// No method or no seed.
    #[error("an experiment needs at least one method and one seed")]
    Empty,
    /// A shared input (the demonstration file, a plot) is unusable.
    #[error(transparent)]
    Job(#[from] JobError),
    /// The environment is unknown.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// The demonstrations do not parse.
    #[error(transparent)]
    Demos(#[from] DemoError),
    /// A file cannot be read.
    #[error("cannot read '{}': {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The worker threads cannot be started.
    #[error("cannot start {jobs} worker threads: {source}")]
    Threads {
        /// How many were asked for.
        jobs: usize,
        /// The cause.
        source: rayon::ThreadPoolBuildError,
    },
    /// One run failed to train or to checkpoint.
    #[error("{method} seed {seed}: {source}")]
    Run {
        /// The run's learner.
        method: Method,
        /// The run's seed.
        seed: u64,
        /// The cause.
        source: TrainError,
    },
    /// One run's conservative verdict cannot be built.
    #[error("{method} seed {seed}: {source}")]
    Verdict {
        /// The run's learner.
        method: Method,
        /// The run's seed.
        seed: u64,
        /// The cause.
        source: VerdictError,
    },
    /// A run's `verdict.json` is not valid.
    #[error("'{}': {source}", path.display())]
    VerdictFile {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: serde_json::Error,
    },
    /// A run's `log.csv` cannot be read.
    #[error(transparent)]
    Log(#[from] LogError),
    /// A file cannot be written.
    #[error(transparent)]
    Write(#[from] WriteError),
    /// A curve cannot be drawn.
    #[error(transparent)]
    Plot(#[from] PlotError),
    /// `--vote K` needs a number of seeds that `K` divides.
    #[error("a vote of {k} needs a multiple of {k} seeds (got {seeds})")]
    VoteBlocks {
        /// Runs per vote.
        k: usize,
        /// Seeds of the experiment.
        seeds: usize,
    },
    /// The environment has no IoU grid to vote on.
    #[error("'{0}' has no IoU grid to vote on")]
    NoGrid(String),
    /// A run's vote peer failed.
    #[error("{method} seed {seed}: {source}")]
    Peer {
        /// The run's learner.
        method: Method,
        /// The run's seed.
        seed: u64,
        /// The cause.
        source: PeerError,
    },
}

/// What to run.
#[derive(Clone, Debug)]
pub struct Experiment {
    /// The configuration every run starts from (its `method` and `seed` are replaced per run).
    pub base: TrainConfig,
    /// The learners to compare.
    pub methods: Vec<Method>,
    /// The seeds; every method runs with each.
    pub seeds: Vec<u64>,
    /// The demonstration CSV.
    pub demos: PathBuf,
    /// The output folder.
    pub out: PathBuf,
    /// Runs at once (each run is single-threaded at heart; one per core is right).
    pub jobs: usize,
    /// The iterations (from 0) at which the first seed's learned constraint is drawn.
    pub snapshots: Vec<usize>,
}

/// The figures of one finished run.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSummary {
    /// The learner.
    pub method: Method,
    /// The seed.
    pub seed: u64,
    /// Environment steps of the whole run.
    pub timesteps: usize,
    /// IoU after the last iteration.
    pub final_iou: f64,
    /// Violation rate after the last iteration.
    pub final_violation: f64,
    /// Mean IoU over the last quarter of the iterations.
    pub late_iou: f64,
    /// Mean violation rate over the last quarter of the iterations.
    pub late_violation: f64,
    /// Fraction of evaluation episodes with any violation, after the last iteration.
    pub final_episodes_violating: f64,
    /// False-feasible fraction on the grid after the last iteration.
    pub final_false_feasible: f64,
    /// Intrusion depth on the grid after the last iteration (state units).
    pub final_intrusion_depth: f64,
    /// False-infeasible fraction on the grid after the last iteration.
    pub final_false_infeasible: f64,
    /// Wall-clock seconds of all iterations.
    pub seconds: f64,
    /// The conservative verdict of the final iteration (None: not built, e.g. MECL or `members = 0`).
    pub verdict: Option<VerdictEvaluation>,
}

/// The run folder of one method and seed.
pub fn run_dir(out: &Path, method: Method, seed: u64) -> PathBuf {
    out.join("runs").join(format!("{method}-seed{seed}"))
}

impl RunSummary {
    /// The figures of a run from its log columns.
    pub fn from_log(method: Method, seed: u64, log: &LogColumns) -> Self {
        let n = log.iou.len();
        let late = n - n.div_ceil(4).min(n);
        let late_mean = |v: &[f64]| mean_std(&v[late..]).0;
        RunSummary {
            method,
            seed,
            timesteps: log.timesteps.last().copied().unwrap_or(0.0) as usize,
            final_iou: log.iou.last().copied().unwrap_or(f64::NAN),
            final_violation: log.violation.last().copied().unwrap_or(f64::NAN),
            late_iou: late_mean(&log.iou),
            late_violation: late_mean(&log.violation),
            final_episodes_violating: log.episodes_violating.last().copied().unwrap_or(f64::NAN),
            final_false_feasible: log.false_feasible.last().copied().unwrap_or(f64::NAN),
            final_intrusion_depth: log.intrusion_depth.last().copied().unwrap_or(f64::NAN),
            final_false_infeasible: log.false_infeasible.last().copied().unwrap_or(f64::NAN),
            seconds: log.seconds.iter().sum(),
            verdict: None,
        }
    }
}

/// The configuration of one run of the experiment.
pub fn run_config(base: &TrainConfig, method: Method, seed: u64) -> TrainConfig {
    TrainConfig {
        seed,
        ..base.with_method(method)
    }
}

/// Runs (or reuses) every run, then writes the table and the curves. `progress` receives one line
/// per finished iteration or run, from any thread. Errors are one line.
pub fn run(
    exp: &Experiment,
    progress: &(dyn Fn(String) + Sync),
) -> Result<Vec<RunSummary>, ExperimentError> {
    if exp.methods.is_empty() || exp.seeds.is_empty() {
        return Err(ExperimentError::Empty);
    }
    // Validate the inputs once before anything runs.
    let demo_text = read_demos_text(&exp.demos, &exp.base.env)?;
    let env = by_name(&exp.base.env, exp.base.variant)?;
    let demos = Demonstrations::parse(&demo_text, &exp.demos.display().to_string(), env.as_ref())?;
    create_dir(&exp.out.join("runs"))?;

    let mut runs: Vec<(Method, u64)> = Vec::new();
    for &seed in &exp.seeds {
        for &m in &exp.methods {
            runs.push((m, seed));
        }
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(exp.jobs.max(1))
        .build()
        .map_err(|source| ExperimentError::Threads {
            jobs: exp.jobs,
            source,
        })?;
    // Started in order (seed-major), so an interrupted experiment has whole seeds finished.
    let results: Vec<std::sync::Mutex<Result<(), ExperimentError>>> =
        runs.iter().map(|_| std::sync::Mutex::new(Ok(()))).collect();
    pool.scope_fifo(|scope| {
        for (&(m, seed), slot) in runs.iter().zip(&results) {
            let demos = &demos;
            scope.spawn_fifo(move |_| {
                let r = run_one(exp, demos, m, seed, progress);
                *slot.lock().unwrap_or_else(|e| e.into_inner()) = r;
            });
        }
    });
    for r in results {
        r.into_inner().unwrap_or_else(|e| e.into_inner())?;
    }
    aggregate(&exp.out, &exp.base, &exp.methods, &exp.seeds)
}

/// One run: train `method` with `seed` to the end, logging every iteration.
fn run_one(
    exp: &Experiment,
    demos: &Demonstrations,
    method: Method,
    seed: u64,
    progress: &(dyn Fn(String) + Sync),
) -> Result<(), ExperimentError> {
    let config = run_config(&exp.base, method, seed);
    let dir = run_dir(&exp.out, method, seed);
    let config_text = config.to_toml();
    let log_path = dir.join("log.csv");
    let env = by_name(&config.env, config.variant)?;
    // A finished run is reused only if it was trained with this configuration and these demonstrations.
    let demos_id = format!(
        "crc32 {:08x}\n",
        pucl_core::format::crc32(demos.to_csv(env.as_ref()).as_bytes())
    );
    let saved = fs::read_to_string(dir.join("config.toml")).ok();
    let same_data = fs::read_to_string(dir.join("demos.id")).ok().as_deref()
        == Some(demos_id.as_str())
        && read_log(&log_path).is_ok_and(|l| l.iou.len() == config.iterations);
    // The saved configuration, as far as this run's method reads it (a change of another learner's
    // section does not make a run stale).
    let saved_settings = saved
        .as_deref()
        .and_then(|t| TrainConfig::parse(t, "(a finished run)", &[]).ok())
        .map(|c| c.training_settings());
    let settings = config.training_settings();
    let finished = same_data && saved_settings.as_ref() == Some(&settings);
    // Trained with this configuration except for the verdict's settings (`[conservative]` acts
    // after training only, and `vote` adds peers beside the run): the training is reused and the
    // verdict rebuilt.
    let trained = same_data
        && saved_settings.is_some_and(|mut c| {
            c.conservative = config.conservative.clone();
            c.vote = config.vote;
            c == settings
        });
    let wants_verdict = config.conservative.members > 0 && method != Method::Mecl;
    if finished && (!wants_verdict || dir.join(VERDICT_FILE).exists()) {
        progress(format!(
            "{method} seed {seed}: reused the finished run in {}",
            dir.display()
        ));
        if saved.as_deref() != Some(config_text.as_str()) {
            // Same training, other settings of sections it does not read: record today's text.
            write_atomic(&dir.join("config.toml"), config_text.as_bytes())?;
        }
        return Ok(());
    }
    if trained && dir.join("checkpoint").join("latest").exists() {
        // Only the verdict is missing or its settings changed: rebuild it from the final state.
        let mut trainer =
            Trainer::resume(&dir, env.as_ref(), demos.clone()).map_err(run_err(method, seed))?;
        if trainer.finished() {
            progress(format!(
                "{method} seed {seed}: the finished run in {} is reused, its verdict rebuilt",
                dir.display()
            ));
            trainer.config.conservative = config.conservative.clone();
            trainer.config.vote = config.vote;
            let _ = fs::remove_file(dir.join(VERDICT_FILE));
            if wants_verdict {
                write_verdict(exp, &trainer, method, seed, &dir, progress)?;
            }
            write_atomic(&dir.join("config.toml"), config_text.as_bytes())?;
            return Ok(());
        }
    }
    let mut trainer =
        Trainer::new(config.clone(), env.as_ref(), demos.clone()).map_err(run_err(method, seed))?;
    create_dir(&dir)?;
    // The log goes first: a config.toml beside a partial log never looks finished.
    let _ = fs::remove_file(&log_path);
    let _ = fs::remove_file(dir.join(VERDICT_FILE));
    write_atomic(&dir.join("config.toml"), config_text.as_bytes())?;
    write_atomic(&dir.join("demos.id"), demos_id.as_bytes())?;
    let started = Instant::now();
    let snapshot_dir = exp.out.join("snapshots");
    while !trainer.finished() {
        let row = trainer.step().clone();
        write_atomic(&log_path, log_csv(&trainer.state.log).as_bytes())?;
        if seed == exp.seeds[0] && exp.snapshots.contains(&row.iteration) {
            create_dir(&snapshot_dir)?;
            let path = snapshot_dir.join(format!("{method}-iter{:03}.png", row.iteration));
            let title = format!(
                "{} {}, seed {seed}, iteration {} ({} steps): IoU {:.3}",
                config.env,
                method.label(),
                row.iteration,
                row.timesteps,
                row.iou
            );
            constraint_plot(&trainer, None, &path, &title)?;
        }
        progress(format!(
            "{method} seed {seed}: iter {}/{} steps {} IoU {:.3} violation {:.4} ({:.0}s)",
            row.iteration + 1,
            config.iterations,
            row.timesteps,
            row.iou,
            row.violation_rate,
            started.elapsed().as_secs_f64()
        ));
    }
    // The final state (gitignored), so that the verdict can be rebuilt without training again.
    trainer
        .save_checkpoint(&dir)
        .map_err(run_err(method, seed))?;
    if wants_verdict {
        write_verdict(exp, &trainer, method, seed, &dir, progress)?;
    }
    Ok(())
}

/// Builds the conservative verdict `pucl train` would export from a finished run, measures it on the
/// grid (evaluation only) and writes [`VERDICT_FILE`]; for the first seed also its plot. With
/// `vote = K` the run's peers are trained (or reused) in its folder first.
fn write_verdict(
    exp: &Experiment,
    trainer: &Trainer<'_>,
    method: Method,
    seed: u64,
    dir: &Path,
    progress: &(dyn Fn(String) + Sync),
) -> Result<(), ExperimentError> {
    let line = |l: String| progress(format!("{method} seed {seed}: {l}"));
    let peers = train_peers(
        &trainer.config,
        trainer.env(),
        trainer.demos(),
        dir,
        None,
        &line,
    )
    .map_err(|source| ExperimentError::Peer {
        method,
        seed,
        source,
    })?
    .unwrap_or_default();
    let (Some(verdict), Some(grid)) = (conservative::for_run(trainer, &peers), trainer.grid())
    else {
        return Ok(());
    };
    let verdict = match verdict {
        Ok(v) => v,
        Err(e @ VerdictError::EverythingFeasible) => {
            // `pucl train` exports the plain ζθ then; there is no verdict to record.
            progress(format!("{method} seed {seed}: {e}"));
            return Ok(());
        }
        Err(source) => {
            return Err(ExperimentError::Verdict {
                method,
                seed,
                source,
            })
        }
    };
    let ev = VerdictEvaluation::of(&verdict, trainer, grid);
    let json = serde_json::to_string_pretty(&ev).expect("verdict figures serialise") + "\n";
    write_atomic(&dir.join(VERDICT_FILE), json.as_bytes())?;
    if seed == exp.seeds[0] {
        let snapshot_dir = exp.out.join("snapshots");
        create_dir(&snapshot_dir)?;
        let path = snapshot_dir.join(format!("{method}-conservative.png"));
        let title = format!(
            "{} {}, seed {seed}, final: conservative verdict IoU {:.3}, intrusion {:.2}",
            trainer.config.env,
            method.label(),
            ev.iou,
            ev.intrusion_depth
        );
        constraint_plot(trainer, Some(&verdict), &path, &title)?;
    }
    progress(format!(
        "{method} seed {seed}: conservative verdict IoU {:.3} intrusion {:.2} false-feasible {:.4}, \
         filtered violation {:.4} (plain ζθ as the filter: {:.4}) ({:.0}s)",
        ev.iou,
        ev.intrusion_depth,
        ev.false_feasible,
        ev.filtered_violation.rate,
        ev.plain_filtered_violation.rate,
        ev.report.seconds
    ));
    Ok(())
}

/// Reads every run's `log.csv` under `out` and writes `summary.csv`, `results.md`, `iou.png` and
/// `violation.png`. Returns the per-run figures (in method order, then seed order).
pub fn aggregate(
    out: &Path,
    base: &TrainConfig,
    methods: &[Method],
    seeds: &[u64],
) -> Result<Vec<RunSummary>, ExperimentError> {
    let mut summaries = Vec::new();
    let mut iou_series = Vec::new();
    let mut violation_series = Vec::new();
    for &m in methods {
        let logs: Vec<LogColumns> = seeds
            .iter()
            .map(|&s| read_log(&run_dir(out, m, s).join("log.csv")))
            .collect::<Result<_, _>>()?;
        for (log, &s) in logs.iter().zip(seeds) {
            summaries.push(RunSummary {
                verdict: read_verdict(&run_dir(out, m, s))?,
                ..RunSummary::from_log(m, s, log)
            });
        }
        // Curves over the iterations every seed reached; x = mean timesteps at that iteration.
        let n = logs.iter().map(|l| l.iou.len()).min().unwrap_or(0);
        let column = |f: &dyn Fn(&LogColumns) -> &Vec<f64>| -> (Vec<f64>, Vec<f64>) {
            (0..n)
                .map(|i| mean_std(&logs.iter().map(|l| f(l)[i]).collect::<Vec<_>>()))
                .unzip()
        };
        let (x, _) = column(&|l| &l.timesteps);
        let (im, is) = column(&|l| &l.iou);
        let (vm, vs) = column(&|l| &l.violation);
        let std = |v: Vec<f64>| if seeds.len() > 1 { Some(v) } else { None };
        iou_series.push(Series {
            label: m.label().into(),
            x: x.clone(),
            mean: im,
            std: std(is),
        });
        violation_series.push(Series {
            label: m.label().into(),
            x,
            mean: vm,
            std: std(vs),
        });
    }
    let spread = if seeds.len() > 1 {
        format!(", mean ± sample std over {} seeds", seeds.len())
    } else {
        String::new()
    };
    plot::curves(
        &out.join("iou.png"),
        &format!("{}: IoU of the learned constraint{spread}", base.env),
        "IoU",
        &iou_series,
    )?;
    plot::curves(
        &out.join("violation.png"),
        &format!("{}: true-constraint violation rate{spread}", base.env),
        "violation rate",
        &violation_series,
    )?;
    write_atomic(&out.join("summary.csv"), summary_csv(&summaries).as_bytes())?;
    write_atomic(
        &out.join("results.md"),
        results_markdown(base, methods, seeds, &summaries).as_bytes(),
    )?;
    Ok(summaries)
}

/// Majority votes of `k` independent runs per vote ([`votes`]) from the finished runs' checkpoints;
/// writes `votes.md` into the output folder and returns its text.
pub fn vote_report(exp: &Experiment, k: usize) -> Result<String, ExperimentError> {
    let demo_text = read_demos_text(&exp.demos, &exp.base.env)?;
    let env = by_name(&exp.base.env, exp.base.variant)?;
    let demos = Demonstrations::parse(&demo_text, &exp.demos.display().to_string(), env.as_ref())?;
    let all = votes(&exp.out, env.as_ref(), &demos, &exp.methods, &exp.seeds, k)?;
    let text = votes_markdown(&exp.base, &all);
    write_atomic(&exp.out.join("votes.md"), text.as_bytes())?;
    Ok(text)
}

/// A run's [`VERDICT_FILE`], if it has one.
fn read_verdict(dir: &Path) -> Result<Option<VerdictEvaluation>, ExperimentError> {
    let path = dir.join(VERDICT_FILE);
    match fs::read_to_string(&path) {
        Ok(text) => serde_json::from_str(&text)
            .map(Some)
            .map_err(|source| ExperimentError::VerdictFile { path, source }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(source) => Err(ExperimentError::Io { path, source }),
    }
}

/// Puts the run's method and seed before a training error.
fn run_err(method: Method, seed: u64) -> impl FnOnce(TrainError) -> ExperimentError {
    move |source| ExperimentError::Run {
        method,
        seed,
        source,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn late_window() {
        let log = LogColumns {
            timesteps: vec![1.0, 2.0, 3.0, 4.0, 5.0],
            iou: vec![0.0, 0.0, 0.0, 0.5, 1.0],
            violation: vec![1.0; 5],
            seconds: vec![2.0; 5],
            ..LogColumns::default()
        };
        let r = RunSummary::from_log(Method::Pu, 0, &log);
        // ⌈5/4⌉ = 2 last iterations.
        assert_eq!(
            (r.final_iou, r.late_iou, r.timesteps, r.seconds),
            (1.0, 0.75, 5, 10.0)
        );
    }
}
