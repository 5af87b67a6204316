//! The `pucl` command line.

use anyhow::{bail, Context as _, Result};
use clap::{Parser, Subcommand};
use pucl_trainer::atomic::write_atomic;
use pucl_trainer::config::TrainConfig;
use pucl_trainer::demos::Demonstrations;
use pucl_trainer::env::{by_name, Variant};
use pucl_trainer::expert::{self, ExpertConfig};
use std::path::PathBuf;
use std::process::ExitCode;

/// The trainer's allocator (`backend::Allocator`: faster for burn's per-op buffers).
#[global_allocator]
static ALLOCATOR: pucl_trainer::backend::Allocator = pucl_trainer::backend::Allocator;

#[derive(Parser)]
#[command(
    name = "pucl",
    version,
    about = "Learn a robot's safety constraint from demonstrations"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Train an expert with the true constraint and record demonstrations to CSV (settings:
    /// trainer/configs/experts/<env>.toml, or --config FILE, with --set overrides).
    Expert {
        /// Environment: point-circle, point-obstacle or ant-wall (its built-in expert config is used
        /// unless --config).
        #[arg(long)]
        env: Option<String>,
        /// An expert config file (see trainer/configs/experts/); replaces the built-in one.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Override a config key, e.g. --set timesteps=2048 --set ppo.ent_coef=0 (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        overrides: Vec<String>,
        /// The one seed that drives training and the demonstration start states.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output CSV (default: models/demos/<env>.csv; a summary of starts and returns is written
        /// beside it as <stem>.summary.csv).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Also save the trained agent (a PPO checkpoint) into this folder.
        #[arg(long)]
        checkpoint: Option<PathBuf>,
    },
    /// Learn the constraint from demonstrations (PU learning with memory replay) and export a model.
    Train(TrainArgs),
    /// Compare constraint learners (pucl, pu, pu-no-memory, mecl, bc, bc2) over several seeds: per-run
    /// logs, mean ± std curves, tables with 95 % CIs and snapshots of the learned constraint.
    Experiment(ExperimentArgs),
    /// Print a model file's header and metadata (with --json: also its weights and scales).
    Inspect {
        /// The .pucl file (signed or not).
        model: PathBuf,
        /// Print everything as JSON.
        #[arg(long)]
        json: bool,
        /// Verify the file's Ed25519 signature with this public key file (KEY.pub from `pucl keygen`);
        /// an unsigned or wrongly signed file is then an error.
        #[arg(long, value_name = "PUB")]
        key: Option<PathBuf>,
    },
    /// Generate an Ed25519 key pair for signing models (randomness from the operating system, never a
    /// seed): the secret key to KEY (mode 0600), the public key to KEY.pub.
    Keygen {
        /// The secret key file to create (it must not exist).
        #[arg(long, value_name = "KEY")]
        out: PathBuf,
    },
    /// Sign a .pucl model with a secret key from `pucl keygen`; writes <stem>.signed.pucl beside it.
    Sign {
        /// The .pucl file (unsigned).
        model: PathBuf,
        /// The secret key file.
        #[arg(long, value_name = "KEY")]
        key: PathBuf,
        /// Rollback counter stored in the signed trailer (raise it with every release of a model).
        #[arg(long, default_value_t = 0)]
        counter: u32,
        /// Output file (default: <stem>.signed.pucl beside the model).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Rewrite a .pucl file of format version 4 as version 5 (this pucl's), without re-quantisation:
    /// the same model and verdicts, each layer's weights 4-aligned (core/FORMAT.md); the result is
    /// checked to load. A signed file must be upgraded unsigned and signed again.
    Upgrade {
        /// The version-4 .pucl file.
        model: PathBuf,
        /// Output file (default: the model file itself, replaced atomically).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Load a demonstration CSV and print each trajectory's start state and return.
    Demos {
        /// Environment: point-circle, point-obstacle or ant-wall.
        #[arg(long)]
        env: String,
        /// Which numbers the environment uses where paper and code differ.
        #[arg(long, value_enum, default_value = "code")]
        variant: Variant,
        /// The CSV file.
        file: PathBuf,
    },
}

/// How a run's configuration is chosen (shared by `train` and `experiment`).
#[derive(clap::Args)]
struct ConfigArgs {
    /// Environment: point-circle, point-obstacle or ant-wall (its built-in config is used unless --config).
    #[arg(long)]
    env: Option<String>,
    /// A TOML config file (see trainer/configs/); overrides the built-in one.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override a config key, e.g. --set pu.alpha=0.1 --set classifier.hidden=[8,8] (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    overrides: Vec<String>,
    /// Number of iterations (overrides the config's).
    #[arg(long)]
    iterations: Option<usize>,
    /// PPO steps per iteration (overrides the config's policy_timesteps).
    #[arg(long)]
    timesteps_per_iteration: Option<usize>,
    /// Demonstration CSV (default: models/demos/<env>.csv).
    #[arg(long)]
    demos: Option<PathBuf>,
}

impl ConfigArgs {
    /// The configuration from --config / --env plus the flag overrides (and `seed`, if given).
    fn config(&self, seed: Option<u64>) -> Result<TrainConfig> {
        let mut overrides = self.overrides.clone();
        overrides.extend(seed.map(|s| format!("seed={s}")));
        overrides.extend(self.iterations.map(|n| format!("iterations={n}")));
        overrides.extend(
            self.timesteps_per_iteration
                .map(|n| format!("policy_timesteps={n}")),
        );
        Ok(TrainConfig::resolve(
            self.config.as_deref(),
            self.env.as_deref(),
            &overrides,
        )?)
    }

    /// The demonstration file: --demos, or the environment's default.
    fn demos(&self, env: &str) -> PathBuf {
        self.demos
            .clone()
            .unwrap_or_else(|| pucl_trainer::job::default_demos(env))
    }
}

#[derive(clap::Args)]
struct TrainArgs {
    #[command(flatten)]
    configure: ConfigArgs,
    /// The seed (overrides the config's).
    #[arg(long)]
    seed: Option<u64>,
    /// Run directory for config, log and checkpoints (default: runs/<env>-seed<seed>).
    #[arg(long)]
    run_dir: Option<PathBuf>,
    /// Output model (default: models/<env>.pucl); plots and logs go to the folder beside it.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Continue the killed run in this run directory from its last checkpoint (a finished run is
    /// exported again; `--set conservative.*=…` rebuilds its verdict with other settings).
    #[arg(long, value_name = "DIR")]
    resume: Option<PathBuf>,
    /// Stop after this many iterations (the run stays resumable; nothing is exported).
    #[arg(long)]
    stop_after: Option<usize>,
}

#[derive(clap::Args)]
struct ExperimentArgs {
    #[command(flatten)]
    configure: ConfigArgs,
    /// The learners to compare, comma-separated: pucl, pu, pu-no-memory, mecl, bc, bc2.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "pucl,pu,pu-no-memory,mecl,bc2"
    )]
    methods: Vec<pucl_trainer::learners::Method>,
    /// Number of seeds per method (the evaluation protocol fixes 0–9 for the point tasks).
    #[arg(long, default_value_t = 10)]
    seeds: u64,
    /// The first seed (the seeds are first, first + 1, …); the first one's constraint is drawn.
    #[arg(long, default_value_t = 0)]
    first_seed: u64,
    /// Output folder (default: docs/results/<env>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Runs at once (default: the number of cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// Iterations (from 0) at which the first seed's learned constraint is drawn (default: four,
    /// evenly spaced, the last included).
    #[arg(long, value_delimiter = ',')]
    snapshots: Option<Vec<usize>>,
    /// Only rebuild summary.csv, results.md and the curves from the runs' log.csv files.
    #[arg(long)]
    aggregate_only: bool,
    /// Also write votes.md: majority votes on the IoU grid of K independent runs each (the seeds in K
    /// blocks; vote i takes the i-th seed of every block), from the runs' final checkpoints.
    #[arg(long, value_name = "K")]
    vote: Option<usize>,
}

fn experiment(args: ExperimentArgs) -> Result<()> {
    use pucl_trainer::experiment::{self, Experiment};
    let base = args.configure.config(None)?;
    if args.seeds == 0 {
        bail!("--seeds must be at least 1");
    }
    if let Some(k) = args.vote {
        // Refused before anything runs or is rewritten.
        experiment::check_vote_blocks(k, args.seeds as usize)?;
    }
    let env = base.env.clone();
    let last = base.iterations - 1;
    let exp = Experiment {
        methods: args.methods,
        seeds: (args.first_seed..args.first_seed + args.seeds).collect(),
        demos: args.configure.demos(&env),
        out: args
            .out
            .unwrap_or_else(|| PathBuf::from(format!("docs/results/{env}"))),
        jobs: args
            .jobs
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
        snapshots: args
            .snapshots
            .unwrap_or_else(|| (1..=4).map(|q| q * last / 4).collect()),
        base,
    };
    let summaries = if args.aggregate_only {
        experiment::aggregate(&exp.out, &exp.base, &exp.methods, &exp.seeds)?
    } else {
        eprintln!(
            "{}: {} methods × {} seeds, {} at once, into {}",
            env,
            exp.methods.len(),
            exp.seeds.len(),
            exp.jobs,
            exp.out.display()
        );
        experiment::run(&exp, &|line| eprintln!("{line}"))?
    };
    print!(
        "{}",
        experiment::results_markdown(&exp.base, &exp.methods, &exp.seeds, &summaries)
    );
    if let Some(k) = args.vote {
        print!("\n{}", experiment::vote_report(&exp, k)?);
    }
    println!(
        "\nwritten: {}/{{results.md,summary.csv,iou.png,violation.png,runs/,snapshots/}}{}",
        exp.out.display(),
        if args.vote.is_some() {
            " and votes.md"
        } else {
            ""
        }
    );
    Ok(())
}

fn train(args: TrainArgs) -> Result<()> {
    use pucl_trainer::job;
    let (config, resume) = match &args.resume {
        Some(dir) => {
            let c = &args.configure;
            if c.env.is_some()
                || c.config.is_some()
                || c.iterations.is_some()
                || c.timesteps_per_iteration.is_some()
                || c.demos.is_some()
                || args.seed.is_some()
            {
                bail!("--resume continues a run with its own settings: give only --set conservative.*=… (for the export), --out or --stop-after");
            }
            (TrainConfig::read(&dir.join("config.toml"), &[])?, true)
        }
        None => (
            args.configure
                .config(args.seed)
                .context("nothing to train (or continue one with --resume DIR)")?,
            false,
        ),
    };
    let env = config.env.clone();
    let job = job::TrainJob {
        demos: args.configure.demos(&env),
        run_dir: args
            .resume
            .clone()
            .or(args.run_dir)
            .unwrap_or_else(|| job::default_run_dir(&env, config.seed)),
        model: args.out.unwrap_or_else(|| job::default_model(&env)),
        resume,
        max_iterations: args.stop_after,
        verdict_overrides: if resume {
            args.configure.overrides.clone()
        } else {
            Vec::new()
        },
        config,
    };
    let bar = indicatif::ProgressBar::new(job.config.iterations as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    let report = job::run(
        &job,
        &mut |row, total| {
            bar.set_length(total as u64);
            bar.set_position(row.iteration as u64 + 1);
            bar.set_message(format!(
                "steps {} IoU {:.3} violation {:.4} d {:.3} memory {}",
                row.timesteps, row.iou, row.violation_rate, row.d, row.memory_size
            ));
            let restarts = if row.policy_restarts > 0 {
                format!("  fresh policies {}", row.policy_restarts)
            } else {
                String::new()
            };
            let line = format!(
            "iter {:>3}  steps {:>8}  IoU {:.3}  violation {:.4}  learned cost {:.4}  d {:.3}  passed {}/{}  memory {}  loss {:.3}/{:.3}{restarts}  {:.1}s",
            row.iteration, row.timesteps, row.iou, row.violation_rate, row.learned_cost, row.d, row.passed, row.sampled,
            row.memory_size, row.positive_loss, row.negative_loss, row.seconds
        );
            print_above(&bar, line);
        },
        &|line| print_above(&bar, line),
    )?;
    bar.finish_and_clear();
    match (&report.export, &report.model) {
        (Some(x), Some(path)) => println!(
            "{}: float IoU {:.3}, int8 IoU {:.3}, agreement {:.4}, {} bytes (f32 variant {} bytes), logit error bound {:.3}",
            path.display(), x.float_iou, x.quant_iou, x.agreement, x.int8_bytes, x.f32_bytes, x.logit_error_bound
        ),
        _ => println!("stopped after iteration {}; continue with --resume {}", report.log.len(), job.run_dir.display()),
    }
    if let Some(v) = &report.verdict {
        println!(
            "conservative verdict: {} members, margin {}, {:.1} % of held-out demonstration states feasible (calibrated to {:.1} %), \
             members disagree on {:.2} % of the box; vs truth (evaluation only): IoU {:.3}, false-feasible {:.2} %, \
             intrusion depth {:.2}, false-infeasible {:.2} %; the final policy behind it as a runtime filter violates on {:.2} % \
             of steps (behind the plain ζθ: {:.2} %), stopped on {:.2} % (plain: {:.2} %), mean return {:.1} (plain: {:.1}, unfiltered: {:.1}); with the environment's fallback actions (the firmware's fan for the point robots): violates on {:.2} %, stopped on {:.2} %, mean return {:.1}",
            v.report.members, margin_text(&v.report), 100.0 * v.report.held_out_feasible, 100.0 * v.report.calibration,
            100.0 * v.report.spread, v.iou, 100.0 * v.false_feasible, v.intrusion_depth, 100.0 * v.false_infeasible,
            100.0 * v.filtered_violation.rate, 100.0 * v.plain_filtered_violation.rate,
            100.0 * v.filtered_liveness.stopped, 100.0 * v.plain_filtered_liveness.stopped,
            v.filtered_liveness.mean_return, v.plain_filtered_liveness.mean_return, v.unfiltered_return,
            100.0 * v.fan_filtered_violation.rate, 100.0 * v.fan_filtered_liveness.stopped,
            v.fan_filtered_liveness.mean_return
        );
        if let Some(vote) = &v.vote {
            println!(
                "the vote of {} runs (this one and its peers), before members and margin; vs truth (evaluation only): \
                 IoU {:.3}, false-feasible {:.2} %, intrusion depth {:.2}, false-infeasible {:.2} %",
                vote.voters, vote.iou, 100.0 * vote.false_feasible, vote.intrusion_depth, 100.0 * vote.false_infeasible
            );
        }
        if let (Some(p), Some(l)) = (&v.verdict_policy_violation, &v.verdict_policy_liveness) {
            println!(
                "{} against the verdict (conservative.policy_timesteps), unfiltered: \
                 violates on {:.2} % of steps (95 % CI {:.2}–{:.2} %, {:.0} % of episodes), mean return {:.1}",
                v.verdict_policy_start.description(),
                100.0 * p.rate, 100.0 * p.ci_low, 100.0 * p.ci_high, 100.0 * p.episodes_violating, l.mean_return
            );
        }
    }
    Ok(())
}

/// A line above the progress bar; a hidden bar (output not a terminal) prints nothing, so the line
/// goes plainly to stderr then.
fn print_above(bar: &indicatif::ProgressBar, line: String) {
    if bar.is_hidden() {
        eprintln!("{line}");
    } else {
        bar.println(line);
    }
}

/// The verdict's margin: one figure, or with cells of their own the range over the cells.
fn margin_text(r: &pucl_trainer::conservative::VerdictReport) -> String {
    let [lo, hi] = r.margin_range;
    if lo < hi {
        format!(
            "{:.2}–{:.2} by cell ({:.2} where a cell has too few held-out states)",
            lo, hi, r.margin
        )
    } else {
        format!("{:.2}", r.margin)
    }
}

fn inspect(model: &std::path::Path, json: bool, key: Option<&std::path::Path>) -> Result<()> {
    let bytes = pucl_trainer::read::read_limited(model)?;
    let key = key.map(pucl_trainer::sign::read_public).transpose()?;
    let text = pucl_trainer::inspect::describe(&bytes, json, key.as_ref()).with_context(|| {
        match pucl_trainer::upgrade::hint(&bytes) {
            Some(hint) => format!("'{}' ({hint})", model.display()),
            None => format!("'{}'", model.display()),
        }
    })?;
    println!("{text}");
    if !json {
        if let Some(line) = pucl_trainer::inspect::evaluate_against_truth(&bytes) {
            println!("{line}");
        }
    }
    Ok(())
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Expert {
            env,
            config,
            overrides,
            seed,
            out,
            checkpoint,
        } => {
            let config = match (&config, &env) {
                (Some(file), _) => ExpertConfig::read(file, &overrides)?,
                (None, Some(env)) => {
                    // An unknown name is reported as an unknown environment, not a missing config.
                    by_name(env, Variant::Code)?;
                    ExpertConfig::builtin(env, &overrides)?
                }
                (None, None) => bail!("give --env NAME or --config FILE"),
            };
            if let Some(e) = env.as_ref().filter(|e| **e != config.env) {
                bail!(
                    "--env {e} disagrees with the config's env = \"{}\"",
                    config.env
                );
            }
            let name = config.env.clone();
            let env = by_name(&name, config.variant)?;
            let out = out.unwrap_or_else(|| PathBuf::from(format!("models/demos/{name}.csv")));
            // Before the training, so that a bad output folder loses nothing.
            if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
                std::fs::create_dir_all(parent)
                    .with_context(|| format!("cannot create '{}'", parent.display()))?;
            }
            eprintln!(
                "training {name} expert: {} member(s) × {} steps, seeds {seed}..{}",
                config.members,
                config.timesteps,
                seed + config.members.max(1) as u64 - 1
            );
            let report = expert::run_with_progress(env.as_ref(), &config, seed, &mut |s| {
                eprintln!(
                    "  {:>8} steps  return {:>8.3}  true cost/ep {:>7.2}  std {:?}  kl {:.4}  {:.0} steps/s",
                    s.total_timesteps,
                    s.mean_return,
                    s.mean_true_cost.unwrap_or(f32::NAN),
                    s.std.iter().map(|v| (v * 1000.0).round() / 1000.0).collect::<Vec<_>>(),
                    s.approx_kl,
                    s.steps_per_second
                )
            });
            let t = &report.training;
            eprintln!(
                "trained: {} steps at {:.0} steps/s; last episodes: return {:.2}, true cost {:?}",
                t.total_timesteps, t.steps_per_second, t.mean_return, t.mean_true_cost
            );
            if let Some(dir) = checkpoint {
                report.agent.save(&dir)?;
            }
            report.demos.write(&out, env.as_ref())?;
            let summary = out.with_extension("summary.csv");
            write_atomic(&summary, report.demos.summary_csv(env.as_ref()).as_bytes())?;
            let q = expert::quality(env.as_ref(), &report.demos);
            println!(
                "{}: {} demonstrations by member {} ({} rejected for violations), mean return {:.3}, min {:.3}, violations {}{}{}",
                out.display(),
                q.count,
                report.member,
                report.rejected,
                q.mean_return,
                q.min_return,
                q.violations,
                q.max_goal_distance.map(|d| format!(", max final distance to goal {d:.3}")).unwrap_or_default(),
                coverage_text(&q)
            );
            Ok(
                expert::check_acceptance(env.as_ref(), &q, config.demos, config.min_mean_return)
                    .context("expert below acceptance")?,
            )
        }
        Command::Train(args) => train(args),
        Command::Experiment(args) => experiment(args),
        Command::Inspect { model, json, key } => inspect(&model, json, key.as_deref()),
        Command::Keygen { out } => {
            let public = pucl_trainer::sign::keygen(&out)?;
            println!(
                "secret key {} (mode 0600, keep it off the robot), public key {}",
                out.display(),
                public.display()
            );
            Ok(())
        }
        Command::Sign {
            model,
            key,
            counter,
            out,
        } => {
            let written = pucl_trainer::sign::sign_file(&model, &key, counter, out.as_deref())?;
            println!(
                "signed {} (rollback counter {counter}) -> {}",
                model.display(),
                written.display()
            );
            Ok(())
        }
        Command::Upgrade { model, out } => {
            let bytes = pucl_trainer::read::read_limited(&model)?;
            let upgraded = pucl_trainer::upgrade::upgrade_v4(&bytes)
                .with_context(|| format!("'{}'", model.display()))?;
            let out = out.unwrap_or_else(|| model.clone());
            pucl_trainer::atomic::write_atomic(&out, &upgraded)?;
            println!(
                "upgraded {} (format version {} -> {}, {} -> {} bytes) -> {}",
                model.display(),
                pucl_trainer::upgrade::FROM_VERSION,
                pucl_core::FORMAT_VERSION,
                bytes.len(),
                upgraded.len(),
                out.display()
            );
            Ok(())
        }
        Command::Demos {
            env: name,
            variant,
            file,
        } => {
            let env = by_name(&name, variant)?;
            let demos = Demonstrations::read(&file, env.as_ref())?;
            print!("{}", demos.summary_csv(env.as_ref()));
            let q = expert::quality(env.as_ref(), &demos);
            eprintln!(
                "{} trajectories, mean return {:.3} (min {:.3}), violations {}{}",
                q.count,
                q.mean_return,
                q.min_return,
                q.violations,
                coverage_text(&q)
            );
            Ok(())
        }
    }
}

/// ", boundary coverage N %" where the environment has a grid.
fn coverage_text(q: &expert::DemoQuality) -> String {
    q.boundary_coverage
        .map(|c| {
            format!(
                ", true boundary within {} of a demonstration: {:.1} %",
                expert::COVERAGE_RADIUS,
                100.0 * c
            )
        })
        .unwrap_or_default()
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // `{:#}`: the whole chain of causes on one line.
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
