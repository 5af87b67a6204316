//! A training job as the `pucl train` command runs it: validate every input before writing anything,
//! run (or resume) the loop with a checkpoint and a log after every iteration, then export the model and
//! its plots.
//!
//! Files:
//! - the run directory (`runs/<env>-seed<seed>` by default): `config.toml` (the configuration
//!   actually used), `demos.csv` (the demonstrations used), `log.csv`, `checkpoint/`;
//! - the model (`models/<env>.pucl` by default), its f32 variant `<stem>-f32.pucl`, and beside it the
//!   folder `<stem>/` with `constraint.png`, `iou.png`, `violation.png`, `log.csv` and `config.toml`.

use std::fs;
use std::path::{Path, PathBuf};

use crate::atomic::{write_atomic, WriteError};
use crate::config::{ConfigError, TrainConfig};
use crate::conservative::{self, Conservative, VerdictError, VerdictEvaluation};
use crate::demos::{DemoError, Demonstrations};
use crate::env::{by_name, EnvError, Environment};
use crate::export::{self, ExportError, ExportReport};
use crate::plot::{self, HeatmapSpec, PlotError, Series};
use crate::train::{log_csv, IterationLog, TrainError, Trainer};
use crate::vote::{self, Peer, PeerError};

/// Why a job failed (one line, with the file or step concerned).
#[derive(Debug, thiserror::Error)]
pub enum JobError {
    /// The demonstration file cannot be read.
    #[error("cannot read demonstrations '{path}': {source}{hint}")]
    ReadDemos {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
        /// How to record demonstrations, where the file does not exist.
        hint: String,
    },
    /// An override on resume that is not a verdict setting.
    #[error(
        "cannot resume with '{key}': a resumed run keeps its training settings \
         (only conservative.* can be set, for the export)"
    )]
    ResumeOverride {
        /// The override as given.
        key: String,
    },
    /// The run to resume lacks its demonstrations.
    #[error("cannot resume: cannot read '{path}': {source}")]
    ResumeDemos {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// A folder cannot be created.
    #[error("cannot create '{path}': {source}")]
    CreateDir {
        /// The folder.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// Files cannot be written where the job must write them.
    #[error("cannot write to '{path}': {reason}")]
    NotWritable {
        /// The folder.
        path: String,
        /// Why.
        reason: String,
    },
    /// The configuration.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The environment.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// The demonstrations' content.
    #[error(transparent)]
    Demos(#[from] DemoError),
    /// The training loop or its checkpoints.
    #[error(transparent)]
    Train(#[from] TrainError),
    /// Writing a file.
    #[error(transparent)]
    Write(#[from] WriteError),
    /// Encoding or writing the model.
    #[error(transparent)]
    Export(#[from] ExportError),
    /// The conservative verdict.
    #[error(transparent)]
    Verdict(#[from] VerdictError),
    /// A vote peer.
    #[error(transparent)]
    Peer(#[from] PeerError),
    /// A plot.
    #[error(transparent)]
    Plot(#[from] PlotError),
    /// Serialising the verdict's figures.
    #[error("cannot serialise the verdict's figures: {0}")]
    Json(#[from] serde_json::Error),
}

/// Creates a folder and its parents (the one place a missing folder becomes [`JobError::CreateDir`]).
pub(crate) fn create_dir(dir: &Path) -> Result<(), JobError> {
    fs::create_dir_all(dir).map_err(|source| JobError::CreateDir {
        path: dir.display().to_string(),
        source,
    })
}

/// What to run.
#[derive(Clone, Debug)]
pub struct TrainJob {
    /// The configuration (for a fresh run; a resumed run uses the one saved in its run directory).
    pub config: TrainConfig,
    /// The demonstration CSV (for a fresh run).
    pub demos: PathBuf,
    /// The run directory (config, log, checkpoints).
    pub run_dir: PathBuf,
    /// Where the int8 model goes.
    pub model: PathBuf,
    /// Continue the run in `run_dir` from its last checkpoint instead of starting afresh.
    pub resume: bool,
    /// Stop after this many iterations of this invocation (the run stays resumable); `None`: run to
    /// the end and export.
    pub max_iterations: Option<usize>,
    /// With `resume`: `conservative.*` overrides (`key=value`) for the export, e.g. to rebuild a
    /// finished run's verdict with other settings without training again. Training settings come
    /// from the run and cannot change.
    pub verdict_overrides: Vec<String>,
}

/// What a finished job produced.
#[derive(Clone, Debug)]
pub struct JobReport {
    /// The log of every iteration of the run.
    pub log: Vec<IterationLog>,
    /// The export measurements (None when the job stopped before the last iteration).
    pub export: Option<ExportReport>,
    /// The model file written.
    pub model: Option<PathBuf>,
    /// The exported conservative verdict measured against the true constraint on the grid (None when
    /// the plain ζθ was exported or the environment has no grid).
    pub verdict: Option<VerdictEvaluation>,
}

/// The file (in the run directory and beside the model) with the exported conservative verdict's
/// figures, including its evaluation against the true constraint ([`VerdictEvaluation`], JSON).
pub const VERDICT_FILE: &str = "verdict.json";

/// The default demonstration file of an environment.
pub fn default_demos(env: &str) -> PathBuf {
    PathBuf::from(format!("models/demos/{env}.csv"))
}

/// The default run directory.
pub fn default_run_dir(env: &str, seed: u64) -> PathBuf {
    PathBuf::from(format!("runs/{env}-seed{seed}"))
}

/// The default model path.
pub fn default_model(env: &str) -> PathBuf {
    PathBuf::from(format!("models/{env}.pucl"))
}

/// The folder of plots and logs beside a model file.
pub fn artefact_dir(model: &Path) -> PathBuf {
    let stem = model
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "model".into());
    model.with_file_name(stem)
}

/// The text of a demonstration file, or a one-line reason (with a hint to record them where the file
/// does not exist).
pub fn read_demos_text(path: &Path, env: &str) -> Result<String, JobError> {
    fs::read_to_string(path).map_err(|source| {
        let hint = if source.kind() == std::io::ErrorKind::NotFound {
            format!(
                " (record demonstrations with `pucl expert --env {env} --out {}`)",
                path.display()
            )
        } else {
            String::new()
        };
        JobError::ReadDemos {
            path: path.display().to_string(),
            source,
            hint,
        }
    })
}

/// Runs a job; `progress` is called after every iteration of the run, `peer_progress` after every
/// iteration of a vote peer (`vote = K`: the `K − 1` peers train in threads beside the run, in
/// `<run dir>/vote-<k>/`). Errors are one line.
pub fn run(
    job: &TrainJob,
    progress: &mut dyn FnMut(&IterationLog, usize),
    peer_progress: &(dyn Fn(String) + Sync),
) -> Result<JobReport, JobError> {
    // Validate every input before anything is written.
    let (config, demo_text) = if job.resume {
        let cfg_path = job.run_dir.join("config.toml");
        let config = TrainConfig::read(&cfg_path, &[])?;
        let demos = job.run_dir.join("demos.csv");
        let text = fs::read_to_string(&demos).map_err(|source| JobError::ResumeDemos {
            path: demos.display().to_string(),
            source,
        })?;
        (config, text)
    } else {
        (
            job.config.clone(),
            read_demos_text(&job.demos, &job.config.env)?,
        )
    };
    let verdict_config = verdict_settings(&config, &job.verdict_overrides)?;
    let env = by_name(&config.env, config.variant)?;
    let demos = Demonstrations::parse(&demo_text, &job.demos.display().to_string(), env.as_ref())?;
    let peer_demos = demos.clone();
    let art_dir = artefact_dir(&job.model);
    for dir in [&job.run_dir, &art_dir] {
        check_writable(dir)?;
    }
    check_writable(
        job.model
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new(".")),
    )?;

    let mut trainer = if job.resume {
        let mut t = Trainer::resume(&job.run_dir, env.as_ref(), demos)?;
        t.config.conservative = verdict_config;
        t
    } else {
        let t = Trainer::new(config.clone(), env.as_ref(), demos)?;
        create_dir(&job.run_dir)?;
        write_atomic(
            &job.run_dir.join("config.toml"),
            config.to_toml().as_bytes(),
        )?;
        write_atomic(&job.run_dir.join("demos.csv"), demo_text.as_bytes())?;
        t
    };

    // The vote peers train in threads of their own beside the run (each resumes or reuses its own
    // folder), with the run's configuration and the seeds of the peers.
    let peer_config = trainer.config.clone();
    let peers = std::thread::scope(|scope| -> Result<Option<Vec<Peer>>, JobError> {
        let peers = (peer_config.vote > 1).then(|| {
            let (config, env, demos) = (&peer_config, env.as_ref(), &peer_demos);
            let dir = &job.run_dir;
            scope.spawn(move || {
                vote::train_peers(config, env, demos, dir, job.max_iterations, peer_progress)
            })
        });
        let mut ran = 0;
        while !trainer.finished() && job.max_iterations.is_none_or(|m| ran < m) {
            let row = trainer.step().clone();
            trainer.save_checkpoint(&job.run_dir)?;
            write_atomic(
                &job.run_dir.join("log.csv"),
                log_csv(&trainer.state.log).as_bytes(),
            )?;
            ran += 1;
            progress(&row, trainer.config.iterations);
        }
        match peers {
            None => Ok(Some(Vec::new())),
            Some(h) => Ok(h.join().unwrap_or_else(|p| std::panic::resume_unwind(p))?),
        }
    })?;
    let Some(peers) = peers.filter(|_| trainer.finished()) else {
        return Ok(JobReport {
            log: trainer.state.log.clone(),
            export: None,
            model: None,
            verdict: None,
        });
    };

    let RunExport { exported, verdict } = export_run(&trainer, &peers)?;
    if verdict.is_none() && !peers.is_empty() {
        eprintln!(
            "warning: there is no conservative verdict to build the vote on (the learner never \
             had negatives): the run's own plain ζθ is exported, its {} peers are not used",
            peers.len()
        );
    }
    if let Some(v) = verdict.as_ref().filter(|v| v.report.starts_feasible < 1.0) {
        eprintln!(
            "warning: the exported verdict calls {:.0} % of the demonstrations' start states \
             infeasible: a robot started there cannot move behind the filter",
            100.0 * (1.0 - v.report.starts_feasible)
        );
    }
    let st = &trainer.state;
    let evaluation = verdict
        .as_ref()
        .zip(trainer.grid())
        .map(|(v, g)| VerdictEvaluation::of(v, &trainer, g));
    create_dir(&art_dir)?;
    write_plots(&trainer, verdict.as_ref(), env.as_ref(), &art_dir)?;
    write_atomic(&art_dir.join("log.csv"), log_csv(&st.log).as_bytes())?;
    write_atomic(
        &art_dir.join("config.toml"),
        trainer.config.to_toml().as_bytes(),
    )?;
    if let Some(ev) = &evaluation {
        let json = serde_json::to_string_pretty(ev)? + "\n";
        for dir in [&job.run_dir, &art_dir] {
            write_atomic(&dir.join(VERDICT_FILE), json.as_bytes())?;
        }
    }
    export::write(&exported, &job.model)?;
    Ok(JobReport {
        log: st.log.clone(),
        export: Some(exported.report),
        model: Some(job.model.clone()),
        verdict: evaluation,
    })
}

/// The verdict settings of a resumed run with `overrides` (each `conservative.key=value`) applied.
fn verdict_settings(
    config: &TrainConfig,
    overrides: &[String],
) -> Result<conservative::ConservativeConfig, JobError> {
    if let Some(bad) = overrides.iter().find(|o| !o.starts_with("conservative.")) {
        return Err(JobError::ResumeOverride { key: bad.clone() });
    }
    if overrides.is_empty() {
        return Ok(config.conservative.clone());
    }
    let text = config.to_toml();
    Ok(TrainConfig::parse(&text, "(the resumed run)", overrides)?.conservative)
}

/// A finished run's export, before anything is written.
pub struct RunExport {
    /// The encoded files and what the export measured.
    pub exported: export::Exported,
    /// The conservative verdict the files hold (None: they hold the plain ζθ at its threshold `d`).
    pub verdict: Option<Conservative>,
}

/// Encodes a finished run's final verdict (no model selection that would need the true constraint):
/// the conservative verdict distilled from an ensemble when the configuration asks for one (the
/// default) and the learner has PU-style negatives, built on the majority of the run and its vote
/// `peers` (none for a run alone), else the plain ζθ at `d`. The int8 calibration box spans the
/// demonstration states, the last policy samples and the grid.
pub fn export_run(trainer: &Trainer<'_>, peers: &[Peer]) -> Result<RunExport, JobError> {
    let verdict = match conservative::for_run(trainer, peers) {
        // The plain ζθ (member 0) calls the whole box feasible too: exporting it loses nothing.
        Some(Err(e @ VerdictError::EverythingFeasible)) => {
            eprintln!("warning: {e}; exporting the plain ζθ");
            None
        }
        other => other.transpose()?,
    };
    let st = &trainer.state;
    let calibration: Vec<Vec<f32>> = trainer
        .demo_states()
        .iter()
        .chain(&st.last_samples)
        .cloned()
        .collect();
    let (zeta, d) = match &verdict {
        Some(v) => (&v.student, 0.5),
        None => (&st.zeta, st.d),
    };
    let exported = export::encode(
        zeta,
        d,
        verdict.as_ref().map(|v| &v.report),
        trainer.env(),
        &calibration,
        trainer.config.seed,
    )?;
    Ok(RunExport { exported, verdict })
}

/// Fails with a one-line reason unless files can be created in `dir` (or in its nearest existing
/// ancestor, where `dir` does not exist yet). Creates nothing that stays.
fn check_writable(dir: &Path) -> Result<(), JobError> {
    let mut probe_dir = dir;
    while !probe_dir.exists() {
        match probe_dir.parent() {
            Some(p) if !p.as_os_str().is_empty() => probe_dir = p,
            _ => {
                probe_dir = Path::new(".");
                break;
            }
        }
    }
    let not_writable = |reason: String| JobError::NotWritable {
        path: dir.display().to_string(),
        reason,
    };
    if !probe_dir.is_dir() {
        let reason = format!("'{}' is not a directory", probe_dir.display());
        return Err(not_writable(reason));
    }
    let probe = probe_dir.join(format!(".pucl-write-probe-{}", std::process::id()));
    fs::write(&probe, b"").map_err(|e| not_writable(e.to_string()))?;
    let _ = fs::remove_file(&probe);
    Ok(())
}

/// The constraint heatmap and the IoU / violation curves of a run.
fn write_plots(
    trainer: &Trainer<'_>,
    verdict: Option<&Conservative>,
    env: &dyn Environment,
    dir: &Path,
) -> Result<(), JobError> {
    let st = &trainer.state;
    let log = &st.log;
    let xs: Vec<f64> = log.iter().map(|r| r.timesteps as f64).collect();
    let series = |label: &str, ys: Vec<f64>| Series {
        label: label.into(),
        x: xs.clone(),
        mean: ys,
        std: None,
    };
    let method = trainer.config.method.label();
    plot::curves(
        &dir.join("iou.png"),
        &format!("{}: IoU", env.name()),
        "IoU",
        &[series(method, log.iter().map(|r| r.iou as f64).collect())],
    )?;
    plot::curves(
        &dir.join("violation.png"),
        &format!("{}: violation rate", env.name()),
        "violation rate",
        &[series(
            method,
            log.iter().map(|r| r.violation_rate as f64).collect(),
        )],
    )?;
    constraint_plot(
        trainer,
        verdict,
        &dir.join("constraint.png"),
        &format!("{}: learned constraint ({method})", env.name()),
    )
}

/// The ζθ heatmap over the grid's two axes with the true boundary, demos, policy and memory, and,
/// given a conservative verdict, its boundary and the band where its members disagree.
pub fn constraint_plot(
    trainer: &Trainer<'_>,
    verdict: Option<&Conservative>,
    path: &Path,
    title: &str,
) -> Result<(), JobError> {
    let Some(grid) = trainer.grid() else {
        return Ok(());
    };
    if grid.axes.len() != 2 {
        return Ok(());
    }
    let st = &trainer.state;
    let (ax, ay) = (grid.axes[0], grid.axes[1]);
    let zeta: Vec<f32> = (0..grid.len())
        .map(|i| st.zeta.zeta(&grid.point(i)))
        .collect();
    let xy = |states: &[Vec<f32>]| -> Vec<(f32, f32)> {
        states.iter().map(|s| (s[ax.index], s[ay.index])).collect()
    };
    let conservative_values: Option<(Vec<f32>, Vec<bool>)> = verdict.map(|v| {
        (0..grid.len())
            .map(|i| {
                let p = grid.point(i);
                (v.student.logit(&p), v.ensemble.disagree(&p))
            })
            .unzip()
    });
    let spec = HeatmapSpec {
        title,
        x: ax,
        y: ay,
        zeta: &zeta,
        true_infeasible: Some(&grid.infeasible),
        threshold: st.d,
        demos: &xy(trainer.demo_states()),
        policy: &xy(&st.last_samples),
        memory: &xy(st.learner.memory.states()),
        conservative: conservative_values.as_ref().map(|(margin, band)| {
            plot::ConservativeOverlay {
                margin,
                disagreement: band,
                members: verdict.map_or(0, |v| v.report.members),
            }
        }),
    };
    Ok(plot::constraint_heatmap(path, &spec)?)
}
