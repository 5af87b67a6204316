//! Training configuration: one TOML file per environment (`trainer/configs/`, built into the binary),
//! overridable key by key from the command line; the configuration actually used is saved beside the run.

use std::path::Path;

use serde::{Deserialize, Serialize};

use serde::de::DeserializeOwned;

use crate::conservative::config::ConservativeConfig;
use crate::env::{Variant, NAMES};
use crate::learners::{Bc, ConstraintLearner, Mecl, MeclConfig, Method, Pu, Pucl, PuclConfig};
use crate::ppo::PpoConfig;
use crate::pu::{ClassifierConfig, PuConfig};
use crate::train::restart::PolicyRestart;
use crate::validate::{require, OutOfRange};

/// Everything that determines a PU training run (with the demonstrations and the seed).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Environment name (`point-circle`, `point-obstacle`).
    pub env: String,
    /// `"code"` (the authors' code values, default) or `"paper"` (the paper-text variants).
    #[serde(default)]
    pub variant: Variant,
    /// The one seed that drives the run.
    pub seed: u64,
    /// The constraint learner: `pu` (default), `pu-no-memory`, `mecl`, `bc` or `bc2`.
    #[serde(default)]
    pub method: Method,
    /// Number of policy/constraint alternations.
    pub iterations: usize,
    /// PPO environment steps per policy update.
    pub policy_timesteps: usize,
    /// PPO environment steps of the first policy update (before any constraint is learned the policy
    /// must first become good enough to beat the demonstrations); default: `policy_timesteps`.
    #[serde(default)]
    pub initial_policy_timesteps: Option<usize>,
    /// Trajectories sampled from each demonstration start per iteration.
    pub rollouts_per_start: usize,
    /// Sampling starts per demonstration: its start state and the states at every `len / K`-th step
    /// along it ([`Demonstrations::sampling_starts`](crate::demos::Demonstrations::sampling_starts));
    /// a sample from step `t` is as long as the rest of the demonstration and is filtered against the
    /// demonstration's return from `t`. 1 (the paper; not written to the TOML): the start state only.
    #[serde(default = "one", skip_serializing_if = "crate::skip::is_one")]
    pub starts_per_demo: usize,
    /// Sample the PU trajectories with the policy's mean action instead of its stochastic actions
    /// (a goal-reaching task's bonus is missed by a jittering policy, so stochastic samples would
    /// rarely beat the demonstrations).
    #[serde(default)]
    pub deterministic_samples: bool,
    /// Stochastic evaluation episodes for the violation rate.
    pub eval_episodes: usize,
    /// Independent runs of the whole loop whose final ζθ vote by majority ([`crate::vote`]): this
    /// run and `vote − 1` peers with seeds of their own, trained beside it; a state is infeasible
    /// where more than half of them call it so, and the conservative verdict is built on that vote
    /// (so it needs `conservative.members ≥ 2`). Odd; 1 (the paper; not written to the TOML): the
    /// run alone.
    #[serde(default = "one", skip_serializing_if = "crate::skip::is_one")]
    pub vote: usize,
    /// Start the policy afresh when it keeps paying the learned cost (`None`, not written: never;
    /// [`PolicyRestart`], `trainer/src/train/restart.rs`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub policy_restart: Option<PolicyRestart>,
    /// The policy learner.
    pub ppo: PpoConfig,
    /// ζθ and its training.
    pub classifier: ClassifierConfig,
    /// Policy filter, threshold and memory.
    pub pu: PuConfig,
    /// The MECL baseline's own settings (used only when `method = "mecl"`).
    #[serde(default)]
    pub mecl: MeclConfig,
    /// The `pucl` learner's own settings (used only when `method = "pucl"`).
    #[serde(default)]
    pub pucl: PuclConfig,
    /// The conservative verdict exported instead of the plain ζθ (`crate::conservative`).
    #[serde(default)]
    pub conservative: ConservativeConfig,
}

/// A configuration problem, with the offending key or file.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// No built-in configuration for this environment.
    #[error("no built-in configuration for environment '{0}' (known: {known})", known = NAMES.join(", "))]
    UnknownEnv(String),
    /// The file cannot be read.
    #[error("cannot read config '{path}': {source}")]
    Unreadable {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The TOML is malformed, has an unknown key or a value of the wrong type.
    #[error("config {source_name}: {message}")]
    Invalid {
        /// Where the text came from.
        source_name: String,
        /// The parser's one-line message.
        message: String,
    },
    /// A value is outside its range.
    #[error("config {source_name}: {source}")]
    OutOfRange {
        /// Where the text came from.
        source_name: String,
        /// The key and its range.
        source: OutOfRange,
    },
    /// A `--set key=value` override is not of that form.
    #[error("override '{0}' is not of the form key=value (e.g. pu.alpha=0.1)")]
    BadOverride(String),
    /// `--env` names another environment than the config file.
    #[error("--env {given} disagrees with the config's env = \"{config}\"")]
    EnvMismatch {
        /// The `--env` value.
        given: String,
        /// The file's `env`.
        config: String,
    },
    /// Neither `--env` nor `--config` was given.
    #[error("give --env NAME ({known}) or --config FILE", known = NAMES.join(", "))]
    NoEnv,
}

/// Each built-in environment's training configuration (`trainer/configs/<env>.toml`) and expert
/// configuration (`trainer/configs/experts/<env>.toml`, read by `pucl expert`).
const BUILTIN: [(&str, &str, &str); 3] = [
    (
        "point-circle",
        include_str!("../configs/point-circle.toml"),
        include_str!("../configs/experts/point-circle.toml"),
    ),
    (
        "point-obstacle",
        include_str!("../configs/point-obstacle.toml"),
        include_str!("../configs/experts/point-obstacle.toml"),
    ),
    (
        "ant-wall",
        include_str!("../configs/ant-wall.toml"),
        include_str!("../configs/experts/ant-wall.toml"),
    ),
];

fn builtin(env: &str) -> Result<&'static (&'static str, &'static str, &'static str), ConfigError> {
    BUILTIN
        .iter()
        .find(|(name, _, _)| *name == env)
        .ok_or_else(|| ConfigError::UnknownEnv(env.to_string()))
}

/// The built-in training configuration text of an environment (`trainer/configs/<env>.toml`).
pub fn builtin_text(env: &str) -> Result<&'static str, ConfigError> {
    builtin(env).map(|b| b.1)
}

/// The built-in expert configuration text of an environment (`trainer/configs/experts/<env>.toml`).
pub fn builtin_expert_text(env: &str) -> Result<&'static str, ConfigError> {
    builtin(env).map(|b| b.2)
}

/// Reads a file's text, naming the file in the error.
pub fn read_text(path: &Path) -> Result<String, ConfigError> {
    std::fs::read_to_string(path).map_err(|source| ConfigError::Unreadable {
        path: path.display().to_string(),
        source,
    })
}

/// Parses TOML text into `T` after applying overrides such as `pu.alpha=0.1` or
/// `classifier.hidden=[8,8]` (values are TOML; a bare word is taken as a string); `upgrade` may
/// rewrite the table first (old spellings). Shared by the training and the expert configurations.
pub fn parse_toml<T: DeserializeOwned>(
    text: &str,
    source_name: &str,
    overrides: &[String],
    upgrade: impl FnOnce(&mut toml::Table),
) -> Result<T, ConfigError> {
    let invalid = |message: String| ConfigError::Invalid {
        source_name: source_name.to_string(),
        message,
    };
    let mut table: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| invalid(one_line(&e.to_string())))?;
    upgrade(&mut table);
    for o in overrides {
        let (key, value) = o
            .split_once('=')
            .ok_or_else(|| ConfigError::BadOverride(o.clone()))?;
        let value = parse_value(value.trim());
        set_path(&mut table, key.trim(), value).map_err(invalid)?;
    }
    toml::Value::Table(table)
        .try_into()
        .map_err(|e: toml::de::Error| invalid(one_line(&e.to_string())))
}

impl TrainConfig {
    /// The built-in configuration of an environment.
    pub fn builtin(env: &str) -> Result<Self, ConfigError> {
        Self::parse(builtin_text(env)?, &format!("(built-in {env})"), &[])
    }

    /// Reads a configuration file, then applies `key=value` overrides.
    pub fn read(path: &Path, overrides: &[String]) -> Result<Self, ConfigError> {
        let text = read_text(path)?;
        Self::parse(&text, &format!("'{}'", path.display()), overrides)
    }

    /// Parses TOML text and applies overrides such as `pu.alpha=0.1` or `classifier.hidden=[8,8]`
    /// (values are TOML; a bare word is taken as a string).
    pub fn parse(text: &str, source_name: &str, overrides: &[String]) -> Result<Self, ConfigError> {
        let config: TrainConfig = parse_toml(text, source_name, overrides, |table| {
            // Configurations saved before the learners existed said `pu.memory = false` for the
            // ablation; they still load, as `method = "pu-no-memory"`.
            if let Some(toml::Value::Table(pu)) = table.get_mut("pu") {
                if let Some(memory) = pu.remove("memory") {
                    if memory.as_bool() == Some(false) && !table.contains_key("method") {
                        table.insert("method".into(), toml::Value::String("pu-no-memory".into()));
                    }
                }
            }
        })?;
        let config = config.with_method(config.method);
        config
            .validate()
            .map_err(|source| ConfigError::OutOfRange {
                source_name: source_name.to_string(),
                source,
            })?;
        Ok(config)
    }

    /// The configuration from a file or an environment's built-in one, plus overrides; `env` must
    /// agree with the file's when both are given.
    pub fn resolve(
        file: Option<&Path>,
        env: Option<&str>,
        overrides: &[String],
    ) -> Result<Self, ConfigError> {
        match (file, env) {
            (Some(file), env) => {
                let c = Self::read(file, overrides)?;
                match env {
                    Some(e) if e != c.env => Err(ConfigError::EnvMismatch {
                        given: e.to_string(),
                        config: c.env,
                    }),
                    _ => Ok(c),
                }
            }
            (None, Some(env)) => {
                Self::parse(builtin_text(env)?, &format!("(built-in {env})"), overrides)
            }
            (None, None) => Err(ConfigError::NoEnv),
        }
    }

    /// The constraint learner of this run's `method`, with its settings.
    pub fn learner(&self) -> Box<dyn ConstraintLearner> {
        match self.method {
            Method::Pu => Box::new(Pu {
                config: self.pu.clone(),
                memory: true,
            }),
            Method::PuNoMemory => Box::new(Pu {
                config: self.pu.clone(),
                memory: false,
            }),
            Method::Pucl => Box::new(Pucl {
                pu: self.pu.clone(),
                config: self.pucl.clone(),
            }),
            Method::Mecl => Box::new(Mecl {
                config: self.mecl.clone(),
            }),
            Method::Bc => Box::new(Bc {
                method: Method::Bc,
                d: 0.5,
            }),
            Method::Bc2 => Box::new(Bc {
                method: Method::Bc2,
                d: 0.2,
            }),
        }
    }

    /// The configuration for a run of `method`: the method's own settings (the `[mecl]` table's
    /// `hidden`, `lr`, `penalty_weight`) replace the shared ones, so that the configuration saved with
    /// a run shows what it really used.
    pub fn with_method(&self, method: Method) -> TrainConfig {
        let mut c = self.clone();
        c.method = method;
        if method == Method::Mecl {
            if let Some(h) = &c.mecl.hidden {
                c.classifier.hidden = h.clone();
            }
            if let Some(lr) = c.mecl.lr {
                c.classifier.lr = lr;
            }
            if let Some(w) = c.mecl.penalty_weight {
                c.ppo.penalty_weight = w;
            }
        }
        if method == Method::Pucl {
            if let Some(h) = &c.pucl.hidden {
                c.classifier.hidden = h.clone();
            }
            if let Some(lr) = c.pucl.lr {
                c.classifier.lr = lr;
            }
            c.classifier.label_smoothing = c.pucl.label_smoothing;
            if let Some(k) = c.pucl.starts_per_demo {
                c.starts_per_demo = k;
            }
        }
        c
    }

    /// This configuration with the sections its method does not read (`[pucl]` unless `method = "pucl"`,
    /// `[mecl]` unless `"mecl"`) set to their defaults: two configurations that train the same run
    /// compare equal so. [`with_method`](Self::with_method) has already copied what those sections
    /// override into the settings the run reads.
    pub fn training_settings(&self) -> TrainConfig {
        let mut c = self.clone();
        if c.method != Method::Pucl {
            c.pucl = PuclConfig::default();
        }
        if c.method != Method::Mecl {
            c.mecl = MeclConfig::default();
        }
        c
    }

    /// Checks value ranges that types cannot express.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        self.pu.label_frequency.validate()?;
        self.pucl.validate()?;
        if let Some(r) = &self.policy_restart {
            r.validate()?;
        }
        self.conservative.validate()?;
        let positive = [
            ("iterations", self.iterations),
            ("rollouts_per_start", self.rollouts_per_start),
            ("starts_per_demo", self.starts_per_demo),
            ("classifier.epochs", self.classifier.epochs),
            ("classifier.batch_size", self.classifier.batch_size),
        ];
        for (key, v) in positive {
            require(v >= 1, key, "at least 1", v)?;
        }
        let n_m = self.pu.memory_fraction;
        require(n_m >= 1.0, "pu.memory_fraction (N_m)", "at least 1", n_m)?;
        let lr = self.classifier.lr;
        require(lr > 0.0, "classifier.lr", "positive", lr)?;
        let k = self.vote;
        require(
            k % 2 == 1,
            "vote",
            "odd (1, 3, 5, …: a majority of an even number can tie)",
            k,
        )?;
        let distils = self.conservative.members >= 2 && self.method != Method::Mecl;
        require(
            k == 1 || distils,
            "vote",
            "1 unless the conservative verdict distils it (conservative.members ≥ 2, not mecl)",
            k,
        )
    }

    /// The configuration as TOML (what is saved beside a run).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("configs serialise")
    }
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

fn parse_value(text: &str) -> toml::Value {
    // Parse as the right-hand side of a TOML assignment; fall back to a plain string.
    format!("v = {text}")
        .parse::<toml::Table>()
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(text.to_string()))
}

fn set_path(table: &mut toml::Table, key: &str, value: toml::Value) -> Result<(), String> {
    let mut parts = key.split('.').peekable();
    let mut current = table;
    while let Some(part) = parts.next() {
        if parts.peek().is_none() {
            current.insert(part.to_string(), value);
            return Ok(());
        }
        current = current
            .entry(part.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
            .ok_or_else(|| format!("override '{key}': '{part}' is not a table"))?;
    }
    Err(format!("override has an empty key: '{key}'"))
}

/// Serde default of `starts_per_demo`: 1, the paper.
fn one() -> usize {
    1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_configs_parse_and_carry_the_paper_values() {
        let c = TrainConfig::builtin("point-circle").unwrap();
        assert_eq!(c.classifier.hidden, vec![4]);
        assert_eq!(c.pu.alpha, 0.05);
        assert_eq!(c.ppo.penalty_weight, 0.5);
        let o = TrainConfig::builtin("point-obstacle").unwrap();
        assert_eq!(o.classifier.hidden, vec![16, 16]);
        assert_eq!(o.pu.memory_fraction, 3.0);
        assert_eq!(o.ppo.penalty_weight, 1.0);
    }

    #[test]
    fn every_environment_has_its_builtin_configs() {
        let names: Vec<&str> = BUILTIN.iter().map(|b| b.0).collect();
        assert_eq!(names, NAMES);
        for env in NAMES {
            assert_eq!(TrainConfig::builtin(env).unwrap().env, *env);
            assert!(builtin_expert_text(env)
                .unwrap()
                .contains(&format!("env = \"{env}\"")));
        }
    }

    #[test]
    fn overrides_apply_and_round_trip() {
        let text = builtin_text("point-circle").unwrap();
        let c = TrainConfig::parse(
            text,
            "t",
            &[
                "pu.alpha=0.1".into(),
                "classifier.hidden=[8, 8]".into(),
                "seed=3".into(),
            ],
        )
        .unwrap();
        assert_eq!(
            (c.pu.alpha, c.classifier.hidden.clone(), c.seed),
            (0.1, vec![8, 8], 3)
        );
        assert_eq!(TrainConfig::parse(&c.to_toml(), "saved", &[]).unwrap(), c);
    }

    #[test]
    fn configs_saved_before_the_learners_still_load() {
        let text: String = builtin_text("point-circle")
            .unwrap()
            .lines()
            .filter(|l| !l.starts_with("method ="))
            .map(|l| format!("{l}\n"))
            .collect();
        let old = text.replace("[pu]\n", "[pu]\nmemory = false\n");
        assert_eq!(
            TrainConfig::parse(&old, "old", &[]).unwrap().method,
            Method::PuNoMemory
        );
        let old = text.replace("[pu]\n", "[pu]\nmemory = true\n");
        assert_eq!(
            TrainConfig::parse(&old, "old", &[]).unwrap().method,
            Method::Pu
        );
    }

    #[test]
    fn bad_keys_and_types_are_named() {
        let text = builtin_text("point-circle").unwrap();
        let err = TrainConfig::parse(text, "t", &["pu.alpah=0.1".into()])
            .unwrap_err()
            .to_string();
        assert!(err.contains("alpah"), "{err}");
        let err = TrainConfig::parse(text, "t", &["iterations=\"many\"".into()])
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("iterations") || err.contains("invalid type"),
            "{err}"
        );
        let err = TrainConfig::parse(text, "t", &["ppo.learning_rat=0.1".into()])
            .unwrap_err()
            .to_string();
        assert!(err.contains("learning_rat"), "{err}");
        assert!(matches!(
            TrainConfig::parse(text, "t", &["nonsense".into()]),
            Err(ConfigError::BadOverride(_))
        ));
        assert!(TrainConfig::parse(text, "t", &["pu.label_frequency=2".into()]).is_err());
        assert!(TrainConfig::builtin("point-nowhere").is_err());
    }
}
