//! The run's checkpoint: `checkpoint/ckpt-NNNN/` holds the PPO agent's files ([`Ppo::save`]: burn
//! records and JSON), `state.json` (ζθ as its float copy, the memory, the RNG position, the log) and
//! `classifier-optim.bin` (ζθ's Adam state, burn's optimiser record); `checkpoint/latest` names the
//! current one.

use std::fs;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::{check_demos, IterationLog, TrainError, TrainState, Trainer};
use crate::atomic::write_atomic;
use crate::backend;
use crate::config::TrainConfig;
use crate::demos::Demonstrations;
use crate::env::Environment;
use crate::learners::LearnerState;
use crate::ppo::Ppo;
use crate::pu::trajectory_memory::TrajectoryMemory;
use crate::pu::{Classifier, FloatMlp, Memory};
use crate::rng::RngState;

const STATE_FILE: &str = "state.json";
const OPTIMISER_FILE: &str = "classifier-optim.bin";

/// What went wrong writing or reading a run's checkpoint; each names the file.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// The run directory has no `checkpoint/latest`.
    #[error("no checkpoint in '{}': {source}", dir.display())]
    Missing {
        /// The run directory.
        dir: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A file or folder could not be read, written or removed.
    #[error("checkpoint '{}': {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// `state.json` is not valid.
    #[error("checkpoint '{}': {source}", path.display())]
    Json {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: serde_json::Error,
    },
    /// `state.json` was written by another version of pucl.
    #[error("checkpoint '{}': version {found} (this pucl reads {CHECKPOINT_VERSION}): resume it with the pucl that wrote it, or start the run afresh", path.display())]
    Version {
        /// The file.
        path: PathBuf,
        /// The version found.
        found: u32,
    },
    /// The checkpoint belongs to another environment.
    #[error("checkpoint '{}': written for '{found}', not '{env}'", path.display())]
    Environment {
        /// The file.
        path: PathBuf,
        /// The checkpoint's environment.
        found: String,
        /// The environment asked for.
        env: String,
    },
    /// The classifier's optimiser state could not be written or restored.
    #[error("checkpoint '{}': {message}", path.display())]
    Optimiser {
        /// The file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// The PPO agent's files.
    #[error(transparent)]
    Ppo(#[from] crate::ppo::CheckpointError),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    }
}

impl<'e> Trainer<'e> {
    /// Writes a checkpoint of the current state into `dir/checkpoint/` (atomically: a new
    /// `ckpt-NNNN` directory, then the `latest` pointer, then the previous one is removed).
    pub fn save_checkpoint(&self, dir: &Path) -> Result<(), TrainError> {
        let root = dir.join("checkpoint");
        let name = format!("ckpt-{:04}", self.state.iteration);
        let ck = root.join(&name);
        if ck.exists() {
            fs::remove_dir_all(&ck).map_err(io(&ck))?;
        }
        fs::create_dir_all(&ck).map_err(io(&ck))?;
        self.state.ppo.save(&ck).map_err(CheckpointError::from)?;
        let st = &self.state;
        let saved = SavedState {
            version: CHECKPOINT_VERSION,
            config: self.config.clone(),
            zeta: st.zeta.clone(),
            f: st.f,
            d: st.d,
            trained: st.trained,
            memory: st.learner.memory.clone(),
            trajectories: st.learner.trajectories.clone(),
            rng: RngState::of(&st.rng),
            iteration: st.iteration,
            log: st.log.clone(),
            last_samples: st.last_samples.clone(),
            last_negatives: st.last_negatives.clone(),
        };
        let state_path = ck.join(STATE_FILE);
        let json = serde_json::to_vec(&saved).map_err(|source| CheckpointError::Json {
            path: state_path.clone(),
            source,
        })?;
        let written = |e: crate::atomic::WriteError| CheckpointError::Io {
            path: e.path,
            source: e.source,
        };
        write_atomic(&state_path, &json).map_err(written)?;
        let optim_path = ck.join(OPTIMISER_FILE);
        let optim =
            st.classifier
                .optimiser_bytes()
                .map_err(|message| CheckpointError::Optimiser {
                    path: optim_path.clone(),
                    message,
                })?;
        write_atomic(&optim_path, &optim).map_err(written)?;
        write_atomic(&root.join("latest"), name.as_bytes()).map_err(written)?;
        // Older checkpoints are no longer needed.
        if let Ok(entries) = fs::read_dir(&root) {
            for e in entries.flatten() {
                let n = e.file_name().to_string_lossy().into_owned();
                if n.starts_with("ckpt-") && n != name {
                    let _ = fs::remove_dir_all(e.path());
                }
            }
        }
        Ok(())
    }

    /// Continues a run from the last checkpoint in `dir/checkpoint/`. The configuration is the one
    /// saved in the checkpoint; `demos` must be the run's demonstrations.
    pub fn resume(
        dir: &Path,
        env: &'e dyn Environment,
        demos: Demonstrations,
    ) -> Result<Self, TrainError> {
        let root = dir.join("checkpoint");
        let latest =
            fs::read_to_string(root.join("latest")).map_err(|source| CheckpointError::Missing {
                dir: dir.to_path_buf(),
                source,
            })?;
        let ck = root.join(latest.trim());
        let state_path = ck.join(STATE_FILE);
        let json_err = |source| CheckpointError::Json {
            path: state_path.clone(),
            source,
        };
        let json = fs::read(&state_path).map_err(io(&state_path))?;
        let mut value: serde_json::Value = serde_json::from_slice(&json).map_err(json_err)?;
        upgrade_saved_config(&mut value);
        let saved: SavedState = serde_json::from_value(value).map_err(json_err)?;
        if saved.version != CHECKPOINT_VERSION {
            return Err(CheckpointError::Version {
                path: state_path,
                found: saved.version,
            }
            .into());
        }
        if saved.config.env != env.name() {
            return Err(CheckpointError::Environment {
                path: state_path,
                found: saved.config.env,
                env: env.name().into(),
            }
            .into());
        }
        let demo_states = check_demos(env, &demos)?;
        let ppo = Ppo::load(&ck, env).map_err(CheckpointError::from)?;
        let mut classifier = Classifier::from_float(
            saved.config.classifier.clone(),
            &saved.zeta,
            &backend::autodiff_device(),
        );
        let optim_path = ck.join(OPTIMISER_FILE);
        let optim = fs::read(&optim_path).map_err(io(&optim_path))?;
        classifier
            .load_optimiser_bytes(optim)
            .map_err(|message| CheckpointError::Optimiser {
                path: optim_path,
                message,
            })?;
        let state = TrainState {
            ppo,
            classifier,
            zeta: saved.zeta,
            f: saved.f,
            d: saved.d,
            trained: saved.trained,
            learner: LearnerState {
                memory: saved.memory,
                trajectories: saved.trajectories,
            },
            rng: saved.rng.restore(),
            iteration: saved.iteration,
            log: saved.log,
            last_samples: saved.last_samples,
            last_negatives: saved.last_negatives,
        };
        let learner = saved.config.learner();
        Ok(Trainer {
            grid: env.grid(),
            config: saved.config,
            env,
            demos,
            demo_states,
            learner,
            state,
        })
    }
}

/// `state.json`'s version (the PPO agent's files carry their own, [`Ppo::save`]).
const CHECKPOINT_VERSION: u32 = 1;

/// What `state.json` holds: the loop's state besides the PPO agent and the classifier's optimiser.
#[derive(Serialize, Deserialize)]
struct SavedState {
    version: u32,
    config: TrainConfig,
    zeta: FloatMlp,
    f: f32,
    d: f32,
    trained: bool,
    /// The learner's state (its memory; the only state any learner keeps).
    memory: Memory,
    /// The trajectory memory of `pucl` (absent in checkpoints written before it existed).
    #[serde(default)]
    trajectories: TrajectoryMemory,
    rng: RngState,
    iteration: usize,
    log: Vec<IterationLog>,
    last_samples: Vec<Vec<f32>>,
    /// The last training update's negatives (absent in checkpoints written before the conservative
    /// verdict existed: a resumed finished run then exports the plain model).
    #[serde(default)]
    last_negatives: Vec<Vec<f32>>,
}

/// Checkpoints written before the constraint learners existed carry `pu.memory` instead of `method`.
fn upgrade_saved_config(saved: &mut serde_json::Value) {
    let Some(config) = saved.get_mut("config").and_then(|c| c.as_object_mut()) else {
        return;
    };
    let memory = config
        .get_mut("pu")
        .and_then(|p| p.as_object_mut())
        .and_then(|p| p.remove("memory"));
    if !config.contains_key("method") {
        let method = if memory.and_then(|m| m.as_bool()) == Some(false) {
            "pu-no-memory"
        } else {
            "pu"
        };
        config.insert("method".into(), serde_json::Value::String(method.into()));
    }
}
