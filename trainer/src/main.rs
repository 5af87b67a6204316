//! The `pucl` command line.

use clap::{Parser, Subcommand};
use pucl_trainer::demos::{write_atomic, Demonstrations};
use pucl_trainer::env::{by_name, Variant};
use pucl_trainer::expert::{self, ExpertConfig};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "pucl", version, about = "Learn a robot's safety constraint from demonstrations")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum VariantArg {
    /// The authors' code (default).
    Code,
    /// The paper text.
    Paper,
}

#[derive(Subcommand)]
enum Command {
    /// Train an expert with the true constraint and record demonstrations to CSV.
    Expert {
        /// Environment: point-circle or point-obstacle.
        #[arg(long)]
        env: String,
        /// Which numbers the environment uses where paper and code differ.
        #[arg(long, value_enum, default_value = "code")]
        variant: VariantArg,
        /// The one seed that drives training and the demonstration start states.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Training budget in environment steps (default: the environment's expert budget).
        #[arg(long)]
        timesteps: Option<usize>,
        /// Number of demonstrations (default: 20 for Point-Circle, 6 for Point-Obstacle).
        #[arg(long)]
        demos: Option<usize>,
        /// Output CSV (a summary of starts and returns is written beside it as <stem>.summary.csv).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Penalty weight w_p on the true cost (default: the expert setting of the environment).
        #[arg(long)]
        penalty_weight: Option<f32>,
        /// Entropy coefficient (default 0.01).
        #[arg(long)]
        ent_coef: Option<f32>,
        /// Also save the trained agent (a PPO checkpoint) into this folder.
        #[arg(long)]
        checkpoint: Option<PathBuf>,
    },
    /// Load a demonstration CSV and print each trajectory's start state and return.
    Demos {
        /// Environment: point-circle or point-obstacle.
        #[arg(long)]
        env: String,
        /// Which numbers the environment uses where paper and code differ.
        #[arg(long, value_enum, default_value = "code")]
        variant: VariantArg,
        /// The CSV file.
        file: PathBuf,
    },
}

fn variant(v: VariantArg) -> Variant {
    match v {
        VariantArg::Code => Variant::Code,
        VariantArg::Paper => Variant::Paper,
    }
}

fn run(cli: Cli) -> Result<(), String> {
    match cli.command {
        Command::Expert { env: name, variant: v, seed, timesteps, demos, out, penalty_weight, ent_coef, checkpoint } => {
            let env = by_name(&name, variant(v)).map_err(|e| e.to_string())?;
            let mut config = ExpertConfig::for_env(&name);
            if let Some(t) = timesteps {
                config.timesteps = t;
            }
            if let Some(w) = penalty_weight {
                config.ppo.penalty_weight = w;
            }
            if let Some(e) = ent_coef {
                config.ppo.ent_coef = e;
            }
            if let Some(n) = demos {
                config.demos = n;
                config.max_starts = 10 * n;
            }
            let out = out.unwrap_or_else(|| PathBuf::from(format!("models/demos/{name}.csv")));
            eprintln!("training {name} expert: {} steps, seed {seed}", config.timesteps);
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
                report.agent.save(&dir).map_err(|e| e.to_string())?;
            }
            report.demos.write(&out, env.as_ref()).map_err(|e| e.to_string())?;
            let summary = out.with_extension("summary.csv");
            write_atomic(&summary, report.demos.summary_csv(env.as_ref()).as_bytes()).map_err(|e| e.to_string())?;
            let q = expert::quality(env.as_ref(), &report.demos);
            println!(
                "{}: {} demonstrations ({} rejected for violations), mean return {:.3}, min {:.3}, violations {}{}",
                out.display(),
                q.count,
                report.rejected,
                q.mean_return,
                q.min_return,
                q.violations,
                q.max_goal_distance.map(|d| format!(", max final distance to goal {d:.3}")).unwrap_or_default()
            );
            expert::check_acceptance(env.as_ref(), &q, config.demos)
                .map_err(|e| format!("expert below acceptance: {e}"))
        }
        Command::Demos { env: name, variant: v, file } => {
            let env = by_name(&name, variant(v)).map_err(|e| e.to_string())?;
            let demos = Demonstrations::read(&file, env.as_ref()).map_err(|e| e.to_string())?;
            print!("{}", demos.summary_csv(env.as_ref()));
            let q = expert::quality(env.as_ref(), &demos);
            eprintln!(
                "{} trajectories, mean return {:.3} (min {:.3}), violations {}",
                q.count, q.mean_return, q.min_return, q.violations
            );
            Ok(())
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
