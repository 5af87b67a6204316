//! The vote: independent runs of the whole loop whose final ζθ decide by majority (`vote = K`).
//!
//! A run's constraint depends on which trajectories happen to pass the policy filter in its first
//! iterations: on Point-Circle about a quarter of single runs keep one wall for the whole run, and
//! independent runs rarely fail the same way (`docs/results/README.md`, session 16). With `vote = K`
//! a run trains `K − 1` *peers* beside itself — the same configuration and demonstrations, each with
//! a seed of its own ([`peer_seed`]), in `<run dir>/vote-<k>/` ([`peer_dir`]) — and a state is
//! infeasible where more than half of the `K` final ζθ call it so (ζ ≤ d; [`majority_margin`]).
//! The conservative verdict takes this majority as its first member and trains its bootstrap members
//! on the negatives of all `K` runs, so the exported file is still one network
//! (`crate::conservative`). Cost: `K` runs (in parallel threads) instead of one.
//!
//! Nothing here reads the true constraint: a peer is an ordinary run, and the vote combines the
//! runs' own verdicts.

use std::path::{Path, PathBuf};

use rand::RngExt;

use crate::atomic::{write_atomic, WriteError};
use crate::config::TrainConfig;
use crate::demos::Demonstrations;
use crate::env::Environment;
use crate::pu::FloatMlp;
use crate::rng;
use crate::train::{log_csv, TrainError, Trainer};

/// A finished peer run: what the vote and the verdict take from it.
#[derive(Clone, Debug)]
pub struct Peer {
    /// Its seed ([`peer_seed`]).
    pub seed: u64,
    /// Its final ζθ.
    pub zeta: FloatMlp,
    /// Its final threshold `d`.
    pub d: f32,
    /// The negatives of its last update that took gradient steps.
    pub negatives: Vec<Vec<f32>>,
    /// Its last policy samples (they widen the verdict's box).
    pub samples: Vec<Vec<f32>>,
    /// Its final iteration's IoU (evaluation only; NaN without a grid).
    pub final_iou: f32,
}

/// Why a peer could not be trained (one line, naming the peer).
#[derive(Debug, thiserror::Error)]
pub enum PeerError {
    /// Its training loop or checkpoints.
    #[error("vote peer {k} (seed {seed}): {source}")]
    Train {
        /// Which peer (1 … K − 1).
        k: usize,
        /// Its seed.
        seed: u64,
        /// The cause.
        source: TrainError,
    },
    /// Writing its files.
    #[error("vote peer {k}: {source}")]
    Write {
        /// Which peer.
        k: usize,
        /// The cause.
        source: WriteError,
    },
}

/// The random stream the peers' seeds are drawn from (apart from every stream of the run itself).
const STREAM_PEER_SEED: u64 = 5_000_000;

/// The seed of peer `k` (1 … K − 1) of a run with `seed`: a draw of its own stream, so peers of
/// neighbouring seeds do not share runs.
pub fn peer_seed(seed: u64, k: usize) -> u64 {
    rng::stream(seed, STREAM_PEER_SEED + k as u64).random()
}

/// The folder of peer `k` inside the run directory.
pub fn peer_dir(run_dir: &Path, k: usize) -> PathBuf {
    run_dir.join(format!("vote-{k}"))
}

/// The configuration of peer `k`: the run's, with the peer's seed and no vote of its own.
pub fn peer_config(config: &TrainConfig, k: usize) -> TrainConfig {
    TrainConfig {
        seed: peer_seed(config.seed, k),
        vote: 1,
        ..config.clone()
    }
}

/// The majority's margin: the median of the voters' margins (`logit − threshold`; an odd number of
/// them), positive iff more than half of them are. One voter: its own margin (nothing allocated: the
/// verdict of a run alone evaluates this per state). No voter: +∞.
pub fn majority_margin(mut margins: impl Iterator<Item = f32>) -> f32 {
    let Some(first) = margins.next() else {
        return f32::INFINITY;
    };
    let Some(second) = margins.next() else {
        return first;
    };
    let mut m: Vec<f32> = [first, second].into_iter().chain(margins).collect();
    let n = m.len();
    *m.select_nth_unstable_by(n / 2, |a, b| a.total_cmp(b)).1
}

/// Trains (or resumes, or reuses when finished) the `vote − 1` peers of a run in `run_dir`, each in a
/// thread of its own, for at most `max_iterations` iterations each in this call. Returns the
/// finished peers, or `None` when some peer stopped before its last iteration. A peer folder whose
/// checkpoint was trained with other settings or demonstrations is trained again from the start; one
/// whose checkpoint cannot be read is an error. `progress` gets a line per peer iteration.
pub fn train_peers(
    config: &TrainConfig,
    env: &dyn Environment,
    demos: &Demonstrations,
    run_dir: &Path,
    max_iterations: Option<usize>,
    progress: &(dyn Fn(String) + Sync),
) -> Result<Option<Vec<Peer>>, PeerError> {
    let results: Vec<Result<Option<Peer>, PeerError>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (1..config.vote)
            .map(|k| {
                scope.spawn(move || {
                    train_peer(config, env, demos, run_dir, k, max_iterations, progress)
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
            .collect()
    });
    let peers: Vec<Option<Peer>> = results.into_iter().collect::<Result<_, _>>()?;
    Ok(peers.into_iter().collect())
}

/// One peer (see [`train_peers`]).
fn train_peer(
    config: &TrainConfig,
    env: &dyn Environment,
    demos: &Demonstrations,
    run_dir: &Path,
    k: usize,
    max_iterations: Option<usize>,
    progress: &(dyn Fn(String) + Sync),
) -> Result<Option<Peer>, PeerError> {
    let cfg = peer_config(config, k);
    let seed = cfg.seed;
    let dir = peer_dir(run_dir, k);
    let train_err = |source| PeerError::Train { k, seed, source };
    let write_err = |source| PeerError::Write { k, source };
    // A checkpoint that cannot be read is an error (as the run's own); one of other settings or
    // demonstrations is stale and trained again.
    let saved = if dir.join("checkpoint").join("latest").exists() {
        Some(Trainer::resume(&dir, env, demos.clone()).map_err(train_err)?)
    } else {
        None
    };
    let saved = saved
        .filter(|t| t.config.training_settings() == cfg.training_settings() && t.demos() == demos);
    let mut trainer = match saved {
        Some(t) => t,
        None => {
            let t = Trainer::new(cfg.clone(), env, demos.clone()).map_err(train_err)?;
            std::fs::create_dir_all(&dir).map_err(|source| {
                write_err(WriteError {
                    path: dir.clone(),
                    source,
                })
            })?;
            let _ = std::fs::remove_file(dir.join("log.csv"));
            write_atomic(&dir.join("config.toml"), cfg.to_toml().as_bytes()).map_err(write_err)?;
            t
        }
    };
    let mut ran = 0;
    while !trainer.finished() && max_iterations.is_none_or(|m| ran < m) {
        let row = trainer.step().clone();
        trainer.save_checkpoint(&dir).map_err(train_err)?;
        write_atomic(&dir.join("log.csv"), log_csv(&trainer.state.log).as_bytes())
            .map_err(write_err)?;
        ran += 1;
        progress(format!(
            "vote peer {k} (seed {seed}): iter {}/{} IoU {:.3} violation {:.4}",
            row.iteration + 1,
            cfg.iterations,
            row.iou,
            row.violation_rate
        ));
    }
    if !trainer.finished() {
        return Ok(None);
    }
    let st = trainer.state;
    Ok(Some(Peer {
        seed,
        final_iou: st.log.last().map_or(f32::NAN, |r| r.iou),
        zeta: st.zeta,
        d: st.d,
        negatives: st.last_negatives,
        samples: st.last_samples,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_majority_margin_is_positive_iff_more_than_half_are() {
        assert_eq!(majority_margin([2.0].into_iter()), 2.0);
        assert_eq!(majority_margin([-1.0, 3.0, 0.5].into_iter()), 0.5);
        assert!(majority_margin([-1.0, -3.0, 0.5].into_iter()) < 0.0);
        assert!(majority_margin([1.0, -3.0, 0.5, -2.0, 4.0].into_iter()) > 0.0);
        assert!(majority_margin([1.0, -3.0, -0.5, -2.0, 4.0].into_iter()) < 0.0);
        assert_eq!(majority_margin(std::iter::empty()), f32::INFINITY);
    }

    #[test]
    fn peers_have_seeds_of_their_own() {
        let seeds: Vec<u64> = (0..4)
            .flat_map(|s| (1..3).map(move |k| peer_seed(s, k)))
            .collect();
        let mut unique = seeds.clone();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(unique.len(), seeds.len());
        assert!(seeds.iter().all(|&p| p > 100));
        assert_eq!(peer_seed(7, 1), peer_seed(7, 1));
    }
}
