//! Seeds and random streams: one seed drives a run, through ChaCha8 streams whose position can be
//! saved in a checkpoint and restored exactly.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// A ChaCha8 stream derived from `seed`, on a numbered sub-stream (`stream` separates the purposes of
/// one run — training, evaluation of iteration k, … — so that one does not shift the other).
pub fn stream(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

/// A stream of `rng`'s seed on sub-stream `stream`, from its start; `rng` is not advanced (a side
/// computation that must not shift the run's own stream).
pub fn side_stream(rng: &ChaCha8Rng, stream: u64) -> ChaCha8Rng {
    let mut side = ChaCha8Rng::from_seed(rng.get_seed());
    side.set_stream(stream);
    side
}

/// The exact position of a ChaCha8 stream, for checkpoints.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct RngState {
    seed: [u8; 32],
    stream: u64,
    word_pos_hi: u64,
    word_pos_lo: u64,
}

impl RngState {
    /// Captures the position of `rng`.
    pub fn of(rng: &ChaCha8Rng) -> Self {
        let pos = rng.get_word_pos();
        RngState {
            seed: rng.get_seed(),
            stream: rng.get_stream(),
            word_pos_hi: (pos >> 64) as u64,
            word_pos_lo: pos as u64,
        }
    }

    /// A stream at the captured position.
    pub fn restore(&self) -> ChaCha8Rng {
        let mut rng = ChaCha8Rng::from_seed(self.seed);
        rng.set_stream(self.stream);
        rng.set_word_pos(((self.word_pos_hi as u128) << 64) | self.word_pos_lo as u128);
        rng
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngExt;

    #[test]
    fn restored_stream_continues_where_it_was() {
        let mut a = stream(7, 3);
        let _: u64 = a.random();
        let saved = RngState::of(&a);
        let next: [u32; 4] = a.random();
        let mut b = saved.restore();
        assert_eq!(b.random::<[u32; 4]>(), next);
        assert_ne!(stream(7, 3).random::<u64>(), stream(7, 4).random::<u64>());
    }
}
