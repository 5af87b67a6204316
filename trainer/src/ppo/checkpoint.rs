//! [`Ppo::save`] and [`Ppo::load`]: the networks as a burn module record, Adam's state as a burn
//! optimiser-state record (both burnpack files), everything else as JSON.
//!
//! A checkpoint folder holds
//! - `ppo-model.bpk`: [`ActorCritic`]'s parameters (values and ids), burn's [`ModuleRecord`];
//! - `ppo-adam.bpk`: Adam's state over the flat parameter vector ([`ActorCritic::flat_params`]),
//!   flattened by burn's [`RecordState`] (absent before the first update);
//! - `ppo.json` (written last): version, environment, configuration, RNG position, normalisers and
//!   the environment copies' states.
//!
//! Version 2 checkpoints (parameters and Adam moments inline in `ppo.json`) still load: their values
//! go into the same architecture, so a run resumed from one ends where the uninterrupted run ends.

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::optim::{AdamState, AdaptiveMomentumState, RecordState, StateSink, StateSource};
use burn::store::ModuleRecord;
use burn::tensor::{Bytes, Tensor, TensorData};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{adam, ActorCritic, PidLagrangian, Ppo, PpoConfig, RunningMeanStd};
use crate::backend;
use crate::env::{Environment, VecEnv, VecEnvState};
use crate::rng::RngState;

const STATE_FILE: &str = "ppo.json";
const MODEL_FILE: &str = "ppo-model.bpk";
const ADAM_FILE: &str = "ppo-adam.bpk";
/// 3: parameters and Adam state in burn records; 2: both inline in `ppo.json` (still read).
const CHECKPOINT_VERSION: u32 = 3;
const LEGACY_VERSION: u32 = 2;
/// The name under which Adam's state is flattened in `ppo-adam.bpk`.
const ADAM_PREFIX: &str = "adam";

/// Errors of [`Ppo::save`] and [`Ppo::load`]; each names the file.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// Reading or writing a file failed.
    #[error("checkpoint '{}': {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A burn module record cannot be encoded or decoded, or does not fit the networks.
    #[error("checkpoint '{}': {source}", path.display())]
    Record {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: burn::store::RecordError,
    },
    /// A burnpack file (Adam's state) cannot be encoded or decoded.
    #[error("checkpoint '{}': {source}", path.display())]
    Pack {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: burn_pack::Error,
    },
    /// The checkpoint's content is not valid.
    #[error("checkpoint '{}': {message}", path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// What `ppo.json` holds.
#[derive(Serialize, Deserialize)]
struct Checkpoint {
    version: u32,
    env: String,
    config: PpoConfig,
    obs_dim: usize,
    act_dim: usize,
    rng: RngState,
    obs_rms: RunningMeanStd,
    ret_rms: RunningMeanStd,
    discounted: Vec<f32>,
    venv: VecEnvState,
    total_steps: usize,
    /// The PID-Lagrangian's state (absent with a fixed penalty weight, and in older checkpoints).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    lagrangian: Option<PidLagrangian>,
    /// Version 2 only: every parameter tensor, in [`ActorCritic::flat_params`]'s order.
    #[serde(default, skip_serializing)]
    params: Vec<LegacyParam>,
    /// Version 2 only: Adam's state.
    #[serde(default, skip_serializing)]
    adam: Option<LegacyAdam>,
}

/// A parameter tensor as version 2 stored it.
#[derive(Deserialize)]
struct LegacyParam {
    shape: Vec<usize>,
    values: Vec<f32>,
}

/// Adam's state as version 2 stored it.
#[derive(Deserialize)]
struct LegacyAdam {
    time: usize,
    moment_1: Vec<f32>,
    moment_2: Vec<f32>,
}

/// Only the version, read first so that an unknown layout gets a clear message.
#[derive(Deserialize)]
struct VersionOnly {
    version: u32,
}

impl Ppo {
    /// Writes a checkpoint into `dir` (each file atomically, `ppo.json` last): weights, Adam state,
    /// normalisers, RNG position and the training environments' states.
    pub fn save(&self, dir: impl AsRef<Path>) -> Result<(), CheckpointError> {
        let dir = dir.as_ref();
        std::fs::create_dir_all(dir).map_err(|source| CheckpointError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        let model = self
            .model
            .clone()
            .into_record()
            .into_bytes()
            .map_err(|source| CheckpointError::Record {
                path: dir.join(MODEL_FILE),
                source,
            })?;
        let adam = self
            .adam_state
            .as_ref()
            .map(|s| {
                adam_bytes(s).map_err(|source| CheckpointError::Pack {
                    path: dir.join(ADAM_FILE),
                    source,
                })
            })
            .transpose()?;
        let ck = Checkpoint {
            version: CHECKPOINT_VERSION,
            env: self.env_name.clone(),
            config: self.config.clone(),
            obs_dim: self.obs_dim,
            act_dim: self.act_dim,
            rng: RngState::of(&self.rng),
            obs_rms: self.obs_rms.clone(),
            ret_rms: self.ret_rms.clone(),
            discounted: self.discounted.clone(),
            venv: self.venv.to_state(),
            total_steps: self.total_steps,
            lagrangian: self.lagrangian.clone(),
            params: Vec::new(),
            adam: None,
        };
        let json = serde_json::to_vec(&ck).expect("checkpoints serialise");
        let (model_path, adam_path, state_path) = (
            dir.join(MODEL_FILE),
            dir.join(ADAM_FILE),
            dir.join(STATE_FILE),
        );
        let mut files: Vec<(&Path, &[u8])> = vec![(&model_path, &model)];
        match &adam {
            Some(bytes) => files.push((&adam_path, bytes)),
            None => match std::fs::remove_file(&adam_path) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                    return Err(CheckpointError::Io {
                        path: adam_path,
                        source: e,
                    })
                }
                _ => {}
            },
        }
        files.push((&state_path, &json));
        crate::atomic::write_atomic_group(&files).map_err(|e| CheckpointError::Io {
            path: e.path,
            source: e.source,
        })
    }

    /// Reads a checkpoint written by [`save`](Self::save) (or a version 2 one) for `env`.
    pub fn load(dir: impl AsRef<Path>, env: &dyn Environment) -> Result<Self, CheckpointError> {
        let dir = dir.as_ref();
        let state_path = dir.join(STATE_FILE);
        let invalid = |path: &Path, message: String| CheckpointError::Invalid {
            path: path.to_path_buf(),
            message,
        };
        let bytes = read(&state_path)?;
        let version = serde_json::from_slice::<VersionOnly>(&bytes)
            .map_err(|e| invalid(&state_path, e.to_string()))?
            .version;
        if version != CHECKPOINT_VERSION && version != LEGACY_VERSION {
            return Err(invalid(
                &state_path,
                format!(
                    "version {version}, this pucl reads versions {LEGACY_VERSION} and \
                     {CHECKPOINT_VERSION}: resume it with the pucl that wrote it, or start the run afresh"
                ),
            ));
        }
        let ck: Checkpoint =
            serde_json::from_slice(&bytes).map_err(|e| invalid(&state_path, e.to_string()))?;
        if ck.env != env.name() || ck.obs_dim != env.obs_dim() || ck.act_dim != env.action_dim() {
            return Err(invalid(
                &state_path,
                format!("written for environment '{}', not '{}'", ck.env, env.name()),
            ));
        }
        if ck.venv.steps.len() != ck.config.n_envs {
            return Err(invalid(
                &state_path,
                "does not match its configuration".into(),
            ));
        }
        // The architecture (its initial values are replaced).
        let model = ActorCritic::new(
            ck.obs_dim,
            ck.act_dim,
            &ck.config.hidden,
            0.0,
            &mut ChaCha8Rng::seed_from_u64(0),
            &backend::autodiff_device(),
        );
        let n_values: usize = model.param_sizes().iter().sum();
        let (model, adam_state) = if version == LEGACY_VERSION {
            legacy(model, &ck, n_values, &state_path)?
        } else {
            let model_path = dir.join(MODEL_FILE);
            let record_err = |source| CheckpointError::Record {
                path: model_path.clone(),
                source,
            };
            let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(read(&model_path)?))
                .map_err(record_err)?;
            let model = model.try_load_record(record).map_err(record_err)?;
            let adam_path = dir.join(ADAM_FILE);
            let adam_state = match std::fs::read(&adam_path) {
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
                Err(source) => {
                    return Err(CheckpointError::Io {
                        path: adam_path,
                        source,
                    })
                }
                Ok(bytes) => Some(adam_from_bytes(bytes, n_values, &adam_path)?),
            };
            (model, adam_state)
        };
        Ok(Ppo {
            env_name: ck.env,
            obs_dim: ck.obs_dim,
            act_dim: ck.act_dim,
            model,
            adam: adam(),
            adam_state,
            rng: ck.rng.restore(),
            obs_rms: ck.obs_rms,
            ret_rms: ck.ret_rms,
            discounted: ck.discounted,
            venv: VecEnv::from_state(env, ck.venv),
            total_steps: ck.total_steps,
            lagrangian: ck
                .lagrangian
                .or_else(|| ck.config.lagrangian.as_ref().map(PidLagrangian::new)),
            config: ck.config,
        })
    }
}

fn read(path: &Path) -> Result<Vec<u8>, CheckpointError> {
    std::fs::read(path).map_err(|source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Adam's state as a burnpack file: its tensors and its step counter, named by [`RecordState`].
fn adam_bytes(state: &AdamState<1>) -> Result<Vec<u8>, burn_pack::Error> {
    let mut sink = StateSink::default();
    state.state_flatten(ADAM_PREFIX, &mut sink);
    let tensors = sink
        .tensors
        .into_iter()
        .map(|(name, data)| {
            let (bytes, shape, dtype) = data.into_parts();
            burn_pack::Tensor::new(name, dtype, shape, None, bytes)
        })
        .collect();
    let writer = sink
        .scalars
        .iter()
        .fold(burn_pack::Writer::new(tensors), |w, (k, v)| {
            w.with_scalar(k, *v)
        });
    writer.into_bytes().map(|b| b.to_vec())
}

/// The inverse of [`adam_bytes`], checked against the number of parameter values.
fn adam_from_bytes(
    bytes: Vec<u8>,
    n_values: usize,
    path: &Path,
) -> Result<AdamState<1>, CheckpointError> {
    let pack = |source| CheckpointError::Pack {
        path: path.to_path_buf(),
        source,
    };
    let invalid = |message: &str| CheckpointError::Invalid {
        path: path.to_path_buf(),
        message: message.into(),
    };
    let reader = burn_pack::Reader::from_bytes(Bytes::from_bytes_vec(bytes)).map_err(pack)?;
    let mut source = StateSource::new(reader.scalars().clone());
    for t in reader.into_tensors().map_err(pack)? {
        let (name, dtype, shape, _, bytes) = t.into_parts().map_err(pack)?;
        source.insert_tensor(name, TensorData::from_bytes(bytes, shape, dtype));
    }
    let state = AdamState::<1>::state_unflatten(ADAM_PREFIX, &mut source, &backend::device())
        .ok_or_else(|| invalid("not an Adam state"))?;
    let m = &state.momentum;
    if m.moment_1.dims() != [n_values] || m.moment_2.dims() != [n_values] {
        return Err(invalid("optimiser state does not match the networks"));
    }
    Ok(state)
}

/// A version 2 checkpoint's parameters and Adam state, loaded into `model`'s architecture.
fn legacy(
    model: ActorCritic,
    ck: &Checkpoint,
    n_values: usize,
    path: &Path,
) -> Result<(ActorCritic, Option<AdamState<1>>), CheckpointError> {
    let invalid = |message: &str| CheckpointError::Invalid {
        path: path.to_path_buf(),
        message: message.into(),
    };
    let sizes = model.param_sizes();
    if ck.params.len() != sizes.len()
        || ck
            .params
            .iter()
            .zip(&sizes)
            .any(|(p, &n)| p.values.len() != n || p.shape.iter().product::<usize>() != n)
    {
        return Err(invalid(
            "version 2 parameters do not match its configuration",
        ));
    }
    let inner = backend::device();
    let vector = |v: Vec<f32>| Tensor::<1>::from_data(TensorData::new(v, [n_values]), &inner);
    let flat: Vec<f32> = ck.params.iter().flat_map(|p| p.values.clone()).collect();
    let model = model.with_flat_params(vector(flat));
    let adam = match &ck.adam {
        None => None,
        Some(a) if a.moment_1.len() == n_values && a.moment_2.len() == n_values => {
            Some(AdamState::new(AdaptiveMomentumState::new(
                a.time,
                vector(a.moment_1.clone()),
                vector(a.moment_2.clone()),
            )))
        }
        Some(_) => return Err(invalid("optimiser state does not match the networks")),
    };
    Ok((model, adam))
}
