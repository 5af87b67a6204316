//! Demonstrations: CSV read/write, start states and returns.
//!
//! The layout is that of the authors' demonstration files: a header `traj,t,<state names>,<action
//! names>` and one row per step, trajectories contiguous, `t` counting from 0 within each. The files
//! carry no rewards: returns are computed by re-simulating each recorded step in the environment
//! ([`Trajectory::from_recorded`]).
//!
//! Numbers are written in Rust's shortest round-trip form (`f32`'s `Display`: `1`, `0.00009960766`),
//! so a written file reads back bit for bit and the committed files are re-written byte for byte;
//! `csv`'s own float form (`ryu`: `1.0`) would change them, so fields are formatted here and
//! `csv` only joins and splits them.

use crate::env::Environment;
use crate::trajectory::Trajectory;
use std::path::{Path, PathBuf};

/// A `csv` writer into memory (`\n` line ends, fields quoted only where needed: never for numbers).
fn csv_writer() -> csv::Writer<Vec<u8>> {
    csv::Writer::from_writer(Vec::new())
}

fn csv_text(w: csv::Writer<Vec<u8>>) -> String {
    String::from_utf8(w.into_inner().expect("in memory")).expect("CSV is UTF-8")
}

/// One place the policy is sampled from: demonstration `demo`'s state at step `from`, with the rest of
/// that demonstration (`len` steps, return `reference_return`) as what a sample must beat.
#[derive(Clone, Debug, PartialEq)]
pub struct SamplingStart {
    /// The demonstration.
    pub demo: usize,
    /// The step of the demonstration the sample starts from.
    pub from: usize,
    /// The sample's length: the demonstration's steps from `from` on.
    pub len: usize,
    /// The demonstration's return from `from` on (its episode return for `from = 0`).
    pub reference_return: f32,
}

/// What went wrong reading or writing demonstrations. Each message names the file and the problem.
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    /// The file could not be read.
    #[error("cannot read demonstrations '{path}': {source}")]
    Unreadable {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file could not be written.
    #[error("cannot write '{path}': {source}")]
    Unwritable {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file has no header line.
    #[error("{path}: empty file, expected a header 'traj,t,{expected}'")]
    Empty {
        /// The file.
        path: String,
        /// The expected columns after `traj,t`.
        expected: String,
    },
    /// A line does not have as many columns as the header requires.
    #[error("{path}: line {line}: wrong column count: expected {expected}, found {found}")]
    WrongColumnCount {
        /// The file.
        path: String,
        /// 1-based line number.
        line: usize,
        /// Columns required.
        expected: usize,
        /// Columns found.
        found: usize,
    },
    /// The header names columns that the environment does not have.
    #[error("{path}: unknown columns '{found}', expected 'traj,t,{expected}'")]
    UnknownColumns {
        /// The file.
        path: String,
        /// The header as found.
        found: String,
        /// The expected columns after `traj,t`.
        expected: String,
    },
    /// A field is not a number (or `traj`/`t` is not a non-negative integer).
    #[error("{path}: line {line}: malformed number '{text}' in column '{column}'")]
    MalformedNumber {
        /// The file.
        path: String,
        /// 1-based line number.
        line: usize,
        /// The column's name.
        column: String,
        /// The text found.
        text: String,
    },
    /// The step counter `t` does not count 0, 1, 2, … within a trajectory.
    #[error(
        "{path}: line {line}: trajectory {traj} has t = {found} where {expected} was expected"
    )]
    StepOutOfOrder {
        /// The file.
        path: String,
        /// 1-based line number.
        line: usize,
        /// The trajectory id.
        traj: u64,
        /// The `t` expected.
        expected: u64,
        /// The `t` found.
        found: u64,
    },
    /// The file has a header but no rows.
    #[error("{path}: no demonstrations (header only)")]
    NoRows {
        /// The file.
        path: String,
    },
}

/// A set of demonstrations of one environment.
#[derive(Clone, Debug, PartialEq)]
pub struct Demonstrations {
    /// The environment's name.
    pub env: String,
    /// The trajectories; their rewards and returns come from re-simulating the recorded steps.
    pub trajectories: Vec<Trajectory>,
}

fn expected_columns(env: &dyn Environment) -> Vec<String> {
    env.state_names()
        .into_iter()
        .chain(env.action_names())
        .collect()
}

impl Demonstrations {
    /// Reads a demonstration CSV of `env` (the authors' files included).
    pub fn read(path: impl AsRef<Path>, env: &dyn Environment) -> Result<Self, DemoError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| DemoError::Unreadable {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, &path.display().to_string(), env)
    }

    /// Parses demonstration CSV text; `source` names it in error messages.
    pub fn parse(text: &str, source: &str, env: &dyn Environment) -> Result<Self, DemoError> {
        let (sd, ad) = (env.state_dim(), env.action_dim());
        let columns: Vec<String> = ["traj", "t"]
            .into_iter()
            .map(String::from)
            .chain(expected_columns(env))
            .collect();
        let expected = columns[2..].join(",");
        // `csv` skips empty lines and takes `\r\n` as a line end; a line of blanks is one empty
        // field, skipped here. Column counts are checked here, with the file's line numbers.
        let mut records = csv::ReaderBuilder::new()
            .has_headers(false)
            .flexible(true)
            .trim(csv::Trim::All)
            .from_reader(text.as_bytes())
            .into_records()
            .filter(|r| !matches!(r, Ok(r) if r.len() == 1 && r[0].is_empty()));
        let line_of = |r: &csv::StringRecord| r.position().map_or(0, |p| p.line() as usize);
        // `csv` fails only on invalid UTF-8 or a failing reader, neither possible on a `&str`.
        let valid = |r: csv::Result<csv::StringRecord>| r.expect("a &str is valid UTF-8");
        let header = records
            .next()
            .ok_or_else(|| DemoError::Empty {
                path: source.into(),
                expected: expected.clone(),
            })
            .map(valid)?;
        if header.len() != columns.len() {
            return Err(DemoError::WrongColumnCount {
                path: source.into(),
                line: line_of(&header),
                expected: columns.len(),
                found: header.len(),
            });
        }
        if header.iter().zip(&columns).any(|(f, c)| f != c) {
            return Err(DemoError::UnknownColumns {
                path: source.into(),
                found: header.iter().collect::<Vec<_>>().join(","),
                expected,
            });
        }

        let mut trajectories = Vec::new();
        let (mut states, mut actions): (Vec<Vec<f32>>, Vec<Vec<f32>>) = (Vec::new(), Vec::new());
        let mut current: Option<u64> = None;
        for record in records {
            let fields = valid(record);
            let line = line_of(&fields);
            if fields.len() != columns.len() {
                return Err(DemoError::WrongColumnCount {
                    path: source.into(),
                    line,
                    expected: columns.len(),
                    found: fields.len(),
                });
            }
            let malformed = |col: usize| DemoError::MalformedNumber {
                path: source.into(),
                line,
                column: columns[col].clone(),
                text: fields[col].into(),
            };
            let traj: u64 = fields[0].parse().map_err(|_| malformed(0))?;
            let t: u64 = fields[1].parse().map_err(|_| malformed(1))?;
            let mut values = Vec::with_capacity(sd + ad);
            for col in 2..columns.len() {
                let v: f32 = fields[col].parse().map_err(|_| malformed(col))?;
                if !v.is_finite() {
                    return Err(malformed(col));
                }
                values.push(v);
            }
            if current != Some(traj) {
                if !states.is_empty() {
                    trajectories.push(Trajectory::from_recorded(
                        env,
                        std::mem::take(&mut states),
                        std::mem::take(&mut actions),
                    ));
                }
                current = Some(traj);
            }
            let expected_t = states.len() as u64;
            if t != expected_t {
                return Err(DemoError::StepOutOfOrder {
                    path: source.into(),
                    line,
                    traj,
                    expected: expected_t,
                    found: t,
                });
            }
            actions.push(values.split_off(sd));
            states.push(values);
        }
        if !states.is_empty() {
            trajectories.push(Trajectory::from_recorded(env, states, actions));
        }
        if trajectories.is_empty() {
            return Err(DemoError::NoRows {
                path: source.into(),
            });
        }
        Ok(Demonstrations {
            env: env.name().to_string(),
            trajectories,
        })
    }

    /// The CSV text of these demonstrations (columns `traj,t,<state names>,<action names>`).
    pub fn to_csv(&self, env: &dyn Environment) -> String {
        let mut w = csv_writer();
        w.write_record(
            ["traj", "t"]
                .into_iter()
                .map(String::from)
                .chain(expected_columns(env)),
        )
        .expect("in memory");
        for (i, tr) in self.trajectories.iter().enumerate() {
            for (t, (s, a)) in tr.states.iter().zip(&tr.actions).enumerate() {
                let numbers = s.iter().chain(a).map(f32::to_string);
                w.write_record([i.to_string(), t.to_string()].into_iter().chain(numbers))
                    .expect("in memory");
            }
        }
        csv_text(w)
    }

    /// Writes the CSV atomically (a temporary file in the same folder, then a rename).
    pub fn write(&self, path: impl AsRef<Path>, env: &dyn Environment) -> Result<(), DemoError> {
        crate::atomic::write_atomic(path.as_ref(), self.to_csv(env).as_bytes()).map_err(|e| {
            DemoError::Unwritable {
                path: e.path,
                source: e.source,
            }
        })
    }

    /// A summary CSV, one row per trajectory: `traj,<start_ state names>,return,length,violations`
    /// (violations: truly infeasible visited states, empty if unknown).
    pub fn summary_csv(&self, env: &dyn Environment) -> String {
        let mut w = csv_writer();
        let starts = env.state_names().into_iter().map(|n| format!("start_{n}"));
        let header = std::iter::once("traj".to_string())
            .chain(starts)
            .chain(["return", "length", "violations"].map(String::from));
        w.write_record(header).expect("in memory");
        for (i, tr) in self.trajectories.iter().enumerate() {
            let violations = tr
                .true_violations(env)
                .map(|v| v.to_string())
                .unwrap_or_default();
            let row = std::iter::once(i.to_string())
                .chain(tr.start().iter().map(f32::to_string))
                .chain([
                    tr.episode_return.to_string(),
                    tr.len().to_string(),
                    violations,
                ]);
            w.write_record(row).expect("in memory");
        }
        csv_text(w)
    }

    /// The start state of each trajectory.
    pub fn starts(&self) -> Vec<Vec<f32>> {
        self.trajectories
            .iter()
            .map(|t| t.start().to_vec())
            .collect()
    }

    /// The places the policy is sampled from, `per_demo` per demonstration (fewer for one shorter than
    /// `per_demo` steps): demonstration `i` from its states at steps `j·len/per_demo`, `j < per_demo`,
    /// each with the rest of the demonstration as its reference (length and return from that step).
    /// `per_demo = 1` gives the start states and the demonstrations' own returns (the paper).
    pub fn sampling_starts(&self, per_demo: usize) -> Vec<SamplingStart> {
        let k = per_demo.max(1);
        let mut out = Vec::new();
        for (demo, t) in self.trajectories.iter().enumerate() {
            let len = t.len();
            let mut last = None;
            for j in 0..k {
                let from = j * len / k;
                if from >= len.max(1) || last == Some(from) {
                    continue;
                }
                last = Some(from);
                let reference_return = if from == 0 {
                    t.episode_return
                } else {
                    t.rewards[from..].iter().sum()
                };
                out.push(SamplingStart {
                    demo,
                    from,
                    len: len - from,
                    reference_return,
                });
            }
        }
        out
    }

    /// The return of each trajectory.
    pub fn returns(&self) -> Vec<f32> {
        self.trajectories.iter().map(|t| t.episode_return).collect()
    }

    /// The mean return.
    pub fn mean_return(&self) -> f32 {
        self.returns().iter().sum::<f32>() / self.trajectories.len().max(1) as f32
    }

    /// All recorded states (before each step) as one flat batch.
    pub fn states_flat(&self) -> Vec<f32> {
        self.trajectories
            .iter()
            .flat_map(|t| t.states.iter().flatten().copied())
            .collect()
    }
}
