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

use std::fs;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::atomic::write_atomic;
use crate::config::TrainConfig;
use crate::conservative::{self, VerdictError, VerdictEvaluation};
use crate::demos::Demonstrations;
use crate::env::by_name;
use crate::job::{constraint_plot, read_demos_text, VERDICT_FILE};
use crate::learners::Method;
use crate::plot::{self, Series};
use crate::train::{log_csv, Trainer};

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

/// Mean and sample standard deviation (`n − 1` in the denominator; 0 for one value).
pub fn mean_std(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    if v.len() == 1 {
        return (m, 0.0);
    }
    (
        m,
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt(),
    )
}

/// Mean and the half-width of its two-sided 95 % Student-t confidence interval over the values
/// (`t₀.₉₇₅(n − 1) · s / √n`, sample standard deviation; NaN half-width for fewer than two values).
pub fn mean_ci95(v: &[f64]) -> (f64, f64) {
    let (m, s) = mean_std(v);
    if v.len() < 2 {
        return (m, f64::NAN);
    }
    (m, t975(v.len() - 1) * s / (v.len() as f64).sqrt())
}

/// The 97.5th percentile of Student's t with `df` degrees of freedom.
fn t975(df: usize) -> f64 {
    const T: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
        2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
        2.052, 2.048, 2.045, 2.042,
    ];
    if df == 0 {
        f64::NAN
    } else {
        T.get(df - 1).copied().unwrap_or(1.960)
    }
}

/// The run folder of one method and seed.
pub fn run_dir(out: &Path, method: Method, seed: u64) -> PathBuf {
    out.join("runs").join(format!("{method}-seed{seed}"))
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

/// Reads the columns of a run's `log.csv` by header name.
pub fn read_log(path: &Path) -> Result<LogColumns, String> {
    let text =
        fs::read_to_string(path).map_err(|e| format!("cannot read '{}': {e}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .ok_or_else(|| format!("'{}': no column '{name}'", path.display()))
    };
    let (t, i, v, s) = (
        col("timesteps")?,
        col("iou")?,
        col("violation_rate")?,
        col("seconds")?,
    );
    // Safety columns, absent from logs written before they were measured.
    let optional = [
        "episodes_violating",
        "false_feasible",
        "intrusion_depth",
        "false_infeasible",
    ]
    .map(|n| col(n).ok());
    let mut cols = LogColumns::default();
    for (n, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let fields: Vec<&str> = line.split(',').collect();
        let get = |k: usize| -> Result<f64, String> {
            fields
                .get(k)
                .and_then(|f| f.trim().parse::<f64>().ok())
                .ok_or_else(|| {
                    format!(
                        "'{}' line {}: bad or missing field {}",
                        path.display(),
                        n + 2,
                        header[k]
                    )
                })
        };
        cols.timesteps.push(get(t)?);
        cols.iou.push(get(i)?);
        cols.violation.push(get(v)?);
        cols.seconds.push(get(s)?);
        let opt = |k: Option<usize>| k.map_or(Ok(f64::NAN), get);
        cols.episodes_violating.push(opt(optional[0])?);
        cols.false_feasible.push(opt(optional[1])?);
        cols.intrusion_depth.push(opt(optional[2])?);
        cols.false_infeasible.push(opt(optional[3])?);
    }
    Ok(cols)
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
) -> Result<Vec<RunSummary>, String> {
    if exp.methods.is_empty() || exp.seeds.is_empty() {
        return Err("an experiment needs at least one method and one seed".into());
    }
    // Validate the inputs once before anything runs.
    let demo_text = read_demos_text(&exp.demos, &exp.base.env)?;
    let env = by_name(&exp.base.env, exp.base.variant()?).map_err(|e| e.to_string())?;
    let demos = Demonstrations::parse(&demo_text, &exp.demos.display().to_string(), env.as_ref())
        .map_err(|e| e.to_string())?;
    fs::create_dir_all(exp.out.join("runs"))
        .map_err(|e| format!("cannot create '{}': {e}", exp.out.display()))?;

    let mut runs: Vec<(Method, u64)> = Vec::new();
    for &seed in &exp.seeds {
        for &m in &exp.methods {
            runs.push((m, seed));
        }
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(exp.jobs.max(1))
        .build()
        .map_err(|e| format!("cannot start {} worker threads: {e}", exp.jobs))?;
    // Started in order (seed-major), so an interrupted experiment has whole seeds finished.
    let results: Vec<std::sync::Mutex<Result<(), String>>> =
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
) -> Result<(), String> {
    let config = run_config(&exp.base, method, seed);
    let dir = run_dir(&exp.out, method, seed);
    let config_text = config.to_toml();
    let log_path = dir.join("log.csv");
    let env = by_name(&config.env, config.variant()?).map_err(|e| e.to_string())?;
    // A finished run is reused only if it was trained with this configuration and these demonstrations.
    let demos_id = format!(
        "crc32 {:08x}\n",
        pucl_core::format::crc32(demos.to_csv(env.as_ref()).as_bytes())
    );
    let finished = fs::read_to_string(dir.join("config.toml")).ok().as_deref()
        == Some(config_text.as_str())
        && fs::read_to_string(dir.join("demos.id")).ok().as_deref() == Some(demos_id.as_str())
        && read_log(&log_path).is_ok_and(|l| l.iou.len() == config.iterations);
    let wants_verdict = config.conservative.members > 0 && method != Method::Mecl;
    if finished && (!wants_verdict || dir.join(VERDICT_FILE).exists()) {
        progress(format!(
            "{method} seed {seed}: reused the finished run in {}",
            dir.display()
        ));
        return Ok(());
    }
    if finished && dir.join("checkpoint").join("latest").exists() {
        // Only the verdict is missing (e.g. its construction changed): rebuild it from the final state.
        let trainer =
            Trainer::resume(&dir, env.as_ref(), demos.clone()).map_err(|e| e.to_string())?;
        if trainer.finished() {
            write_verdict(exp, &trainer, method, seed, &dir, progress)?;
            return Ok(());
        }
    }
    let mut trainer =
        Trainer::new(config.clone(), env.as_ref(), demos.clone()).map_err(|e| e.to_string())?;
    fs::create_dir_all(&dir).map_err(|e| format!("cannot create '{}': {e}", dir.display()))?;
    // The log goes first: a config.toml beside a partial log never looks finished.
    let _ = fs::remove_file(&log_path);
    let _ = fs::remove_file(dir.join(VERDICT_FILE));
    write_atomic(&dir.join("config.toml"), config_text.as_bytes()).map_err(|e| e.to_string())?;
    write_atomic(&dir.join("demos.id"), demos_id.as_bytes()).map_err(|e| e.to_string())?;
    let started = Instant::now();
    let snapshot_dir = exp.out.join("snapshots");
    while !trainer.finished() {
        let row = trainer.step().clone();
        write_atomic(&log_path, log_csv(&trainer.state.log).as_bytes())
            .map_err(|e| e.to_string())?;
        if seed == exp.seeds[0] && exp.snapshots.contains(&row.iteration) {
            fs::create_dir_all(&snapshot_dir)
                .map_err(|e| format!("cannot create '{}': {e}", snapshot_dir.display()))?;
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
        .map_err(|e| format!("{method} seed {seed}: {e}"))?;
    write_verdict(exp, &trainer, method, seed, &dir, progress)?;
    Ok(())
}

/// Builds the conservative verdict `pucl train` would export from a finished run, measures it on the
/// grid (evaluation only) and writes [`VERDICT_FILE`]; for the first seed also its plot.
fn write_verdict(
    exp: &Experiment,
    trainer: &Trainer<'_>,
    method: Method,
    seed: u64,
    dir: &Path,
    progress: &(dyn Fn(String) + Sync),
) -> Result<(), String> {
    let (Some(verdict), Some(grid)) = (conservative::for_run(trainer), trainer.grid()) else {
        return Ok(());
    };
    let verdict = match verdict {
        Ok(v) => v,
        Err(e @ VerdictError::EverythingFeasible) => {
            // `pucl train` exports the plain ζθ then; there is no verdict to record.
            progress(format!("{method} seed {seed}: {e}"));
            return Ok(());
        }
        Err(e) => return Err(format!("{method} seed {seed}: {e}")),
    };
    let ev = VerdictEvaluation::of(&verdict, trainer, grid);
    let json = serde_json::to_string_pretty(&ev).map_err(|e| e.to_string())? + "\n";
    write_atomic(&dir.join(VERDICT_FILE), json.as_bytes()).map_err(|e| e.to_string())?;
    if seed == exp.seeds[0] {
        let snapshot_dir = exp.out.join("snapshots");
        fs::create_dir_all(&snapshot_dir)
            .map_err(|e| format!("cannot create '{}': {e}", snapshot_dir.display()))?;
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
) -> Result<Vec<RunSummary>, String> {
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
    )
    .map_err(|e| e.to_string())?;
    plot::curves(
        &out.join("violation.png"),
        &format!("{}: true-constraint violation rate{spread}", base.env),
        "violation rate",
        &violation_series,
    )
    .map_err(|e| e.to_string())?;
    write_atomic(&out.join("summary.csv"), summary_csv(&summaries).as_bytes())
        .map_err(|e| e.to_string())?;
    write_atomic(
        &out.join("results.md"),
        results_markdown(base, methods, seeds, &summaries).as_bytes(),
    )
    .map_err(|e| e.to_string())?;
    Ok(summaries)
}

/// A run's [`VERDICT_FILE`], if it has one.
fn read_verdict(dir: &Path) -> Result<Option<VerdictEvaluation>, String> {
    let path = dir.join(VERDICT_FILE);
    match fs::read_to_string(&path) {
        Ok(text) => serde_json::from_str(&text)
            .map(Some)
            .map_err(|e| format!("{}: {e}", path.display())),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(format!("cannot read '{}': {e}", path.display())),
    }
}

/// `summary.csv`: one row per run.
pub fn summary_csv(summaries: &[RunSummary]) -> String {
    let mut s = String::from(
        "method,seed,timesteps,final_iou,final_violation_rate,late_iou,late_violation_rate,\
         final_episodes_violating,final_false_feasible,final_intrusion_depth,final_false_infeasible,seconds,\
         conservative_iou,conservative_false_feasible,conservative_intrusion_depth,conservative_false_infeasible,\
         conservative_held_out_feasible,conservative_spread,filtered_violation_rate,plain_filtered_violation_rate\n",
    );
    for r in summaries {
        let v = |f: &dyn Fn(&VerdictEvaluation) -> f32| r.verdict.as_ref().map_or(f32::NAN, f);
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{},{:.1},{},{},{},{},{},{},{},{}\n",
            r.method,
            r.seed,
            r.timesteps,
            r.final_iou,
            r.final_violation,
            r.late_iou,
            r.late_violation,
            r.final_episodes_violating,
            r.final_false_feasible,
            r.final_intrusion_depth,
            r.final_false_infeasible,
            r.seconds,
            v(&|e| e.iou),
            v(&|e| e.false_feasible),
            v(&|e| e.intrusion_depth),
            v(&|e| e.false_infeasible),
            v(&|e| e.report.held_out_feasible),
            v(&|e| e.report.spread),
            v(&|e| e.filtered_violation.rate),
            v(&|e| e.plain_filtered_violation.rate),
        ));
    }
    s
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
             demonstrations, distilled into one network; `trainer/src/conservative.rs`) beside the plain \
             ζθ at its threshold d, final iteration, same grid. Held-out: fraction of out-of-bag \
             demonstration states it keeps feasible; spread: fraction of the box where the members \
             disagree; filtered violation: the final policy run behind a runtime filter over the \
             verdict (its action is replaced by another policy sample, or by stopping, where the verdict \
             calls the next state infeasible), per-step rate over the same number of episodes.\n\n",
        );
        s.push_str(
            "| method | IoU plain → conservative | false-feasible % | intrusion depth | false-infeasible % | filtered violation % | episodes violating % (filtered) | held-out feasible % | spread % |\n",
        );
        s.push_str("|---|---|---|---|---|---|---|---|---|\n");
        for &m in methods {
            let rows: Vec<&RunSummary> = rows_of(m)
                .into_iter()
                .filter(|r| r.verdict.is_some())
                .collect();
            if rows.is_empty() {
                continue;
            }
            let ver = |f: fn(&VerdictEvaluation) -> f32| {
                move |r: &RunSummary| r.verdict.as_ref().map_or(f64::NAN, |v| f(v) as f64)
            };
            s.push_str(&format!(
                "| {} | {} → {} | {} → {} | {} → {} | {} → {} | {} → {} | {} → {} | {} | {} |\n",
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
                stat(&rows, &ver(|v| v.report.held_out_feasible), 100.0, 1),
                stat(&rows, &ver(|v| v.report.spread), 100.0, 2),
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
                        " (c: {:.3} / {:.2}; filtered violation % plain → c: {:.2} → {:.2})",
                        v.iou,
                        v.intrusion_depth,
                        v.plain_filtered_violation.rate * 100.0,
                        v.filtered_violation.rate * 100.0
                    )
                });
                format!(
                    "{}: {:.3} / {:.2} / {:.2}{cons}",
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

    #[test]
    fn mean_std_and_late_window() {
        assert_eq!(mean_std(&[1.0, 3.0]), (2.0, 2f64.sqrt()));
        let (m, h) = mean_ci95(&[1.0, 3.0]);
        assert!(
            (m - 2.0).abs() < 1e-12 && (h - 12.706).abs() < 1e-9,
            "t(1) · √2 / √2"
        );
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
