//! ζθ's first fit, refitted from fresh initialisations when it separates nothing.
//!
//! The first constraint update fits a fresh small network to the demonstrations against the first
//! passing trajectories — samples of a policy that trained without a constraint, which leave the
//! demonstrated region on much of their length. That fit can fail as an optimisation: on
//! Point-Circle seed 9 of the fixed-noise demonstrations (and development seed 105) the `[4]`-unit
//! network ended at a training loss (each class's mean BCE, summed, as `log.csv` records it) of 1.34
//! (1.32), ≈ 2·ln 2, the loss of a network that separates
//! nothing (IoU 0.08 and 0.00), where the other 40 first fits of the committed and development runs
//! ended at ≤ 1.15; every later update warm-starts from it, and seed 9 never recovered
//! (`docs/results/README.md`, session 19). The cure is the textbook one, applied only to a fit that
//! failed: fit again from fresh initialisations and keep the lowest training loss — a figure of the
//! training data only (demonstrations and negatives), never of the true constraint. A fit that
//! separates the data is kept as it is, so a run whose first fit succeeded is byte for byte the run
//! without this module. (Refitting every update from several starts, the warm start among them, was
//! measured too and lost: fresh networks won by small margins and dropped walls that only the warm
//! start still carried.)
//!
//! The first candidate is the run's own classifier with the run's random stream; the fresh ones
//! draw their weights and minibatch order from side streams of the same seed, which do not advance
//! the run's stream. All candidates are scored on the first candidate's training set.

use rand_chacha::ChaCha8Rng;

use super::classifier::{Classifier, FloatMlp};
use crate::rng;

/// Sub-streams of the fresh candidates' random streams (candidate `k` uses `STREAM_BASE + k`).
const STREAM_BASE: u64 = 7_000_000;

/// Mean BCE over the positives plus mean BCE over the negatives (the two halves of the training
/// loss, each class weighted equally as in [`Classifier::train`]); `2·ln 2` separates nothing.
pub fn balanced_bce(zeta: &FloatMlp, positives: &[Vec<f32>], negatives: &[Vec<f32>]) -> f32 {
    // −log σ(z) = softplus(−z), computed without overflow.
    let softplus = |x: f32| x.max(0.0) + (-x.abs()).exp().ln_1p();
    let mean = |v: &[Vec<f32>], sign: f32| {
        if v.is_empty() {
            return 0.0;
        }
        let sum: f64 = v
            .iter()
            .map(|s| softplus(-sign * zeta.logit(s)) as f64)
            .sum();
        (sum / v.len() as f64) as f32
    };
    mean(positives, 1.0) + mean(negatives, -1.0)
}

/// The balanced BCE of a network that separates nothing (ζ = ½ everywhere): `2·ln 2`.
pub const SEPARATES_NOTHING: f32 = 2.0 * std::f32::consts::LN_2;

/// Fits `classifier` with `fit`; when the fit's [`balanced_bce`] on `positives` and its negatives is
/// at least `refit_loss · 2·ln 2`, fits `starts − 1` fresh networks too and keeps the one with the
/// lowest loss on the same data (the earliest on ties). `fit` trains a classifier with the given
/// random stream and returns what the caller needs of the fit and the negatives it trained on last;
/// the kept candidate's are returned, with the number of fits made.
pub fn refit_if_failed<T>(
    classifier: &mut Classifier,
    starts: usize,
    refit_loss: f32,
    positives: &[Vec<f32>],
    rng: &mut ChaCha8Rng,
    mut fit: impl FnMut(&mut Classifier, &mut ChaCha8Rng) -> (T, Vec<Vec<f32>>),
) -> (T, Vec<Vec<f32>>, usize) {
    let (mut best, mut best_negatives) = fit(classifier, rng);
    if starts <= 1 || best_negatives.is_empty() {
        return (best, best_negatives, 1);
    }
    let scored = best_negatives.clone();
    let mut best_loss = balanced_bce(&classifier.to_float(), positives, &scored);
    if best_loss < refit_loss * SEPARATES_NOTHING {
        return (best, best_negatives, 1);
    }
    for k in 1..starts {
        let mut side = rng::side_stream(rng, STREAM_BASE + k as u64);
        let mut candidate = classifier.reinitialised(&mut side);
        let (result, negatives) = fit(&mut candidate, &mut side);
        let loss = balanced_bce(&candidate.to_float(), positives, &scored);
        if loss < best_loss {
            *classifier = candidate;
            best = result;
            best_negatives = negatives;
            best_loss = loss;
        }
    }
    (best, best_negatives, starts)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend;
    use crate::pu::classifier::{ClassifierConfig, Normalisation};

    fn config() -> ClassifierConfig {
        ClassifierConfig {
            hidden: vec![4],
            lr: 0.03,
            epochs: 20,
            batch_size: 64,
            leaky_slope: 0.01,
            label_smoothing: 0.0,
            weight_decay: 0.0,
        }
    }

    /// A band |x| < 1 (positives) against points on both sides of it (negatives).
    fn band() -> (Vec<Vec<f32>>, Vec<Vec<f32>>) {
        let pos = (0..200)
            .map(|i| vec![-0.9 + 1.8 * i as f32 / 199.0])
            .collect();
        let neg = (0..200)
            .map(|i| {
                let x = 1.2 + 0.8 * (i / 2) as f32 / 99.0;
                vec![if i % 2 == 0 { x } else { -x }]
            })
            .collect();
        (pos, neg)
    }

    #[test]
    fn the_loss_of_a_network_that_separates_nothing_is_two_ln_two() {
        let (pos, neg) = band();
        let mut r = rng::stream(1, 0);
        let c = Classifier::new(
            config(),
            vec![0],
            Normalisation::fit(&pos, &[0]),
            &backend::autodiff_device(),
            &mut r,
        );
        let mut flat = c.to_float();
        for layer in &mut flat.layers {
            layer.weights.iter_mut().for_each(|w| *w = 0.0);
            layer.bias.iter_mut().for_each(|b| *b = 0.0);
        }
        let loss = balanced_bce(&flat, &pos, &neg);
        assert!((loss - 2.0 * std::f32::consts::LN_2).abs() < 1e-6, "{loss}");
    }

    #[test]
    fn a_fit_that_separates_the_data_is_kept_and_one_that_does_not_is_refitted() {
        let (pos, neg) = band();
        let fresh = |seed| {
            Classifier::new(
                config(),
                vec![0],
                Normalisation::fit(&pos, &[0]),
                &backend::autodiff_device(),
                &mut rng::stream(seed, 0),
            )
        };
        let plain = {
            let mut c = fresh(3);
            c.train(&pos, &neg, &mut rng::stream(3, 1));
            c.to_float()
        };
        let plain_loss = balanced_bce(&plain, &pos, &neg);
        assert!(plain_loss < 0.5 * SEPARATES_NOTHING, "{plain_loss}");
        let fit =
            |c: &mut Classifier, r: &mut ChaCha8Rng| (c.train(&pos, &neg, r).steps, neg.clone());
        // Separated: kept as it is, whatever the number of starts.
        let mut kept = fresh(3);
        let mut r = rng::stream(3, 1);
        let (_, _, fits) = refit_if_failed(&mut kept, 5, 0.9, &pos, &mut r, fit);
        assert_eq!((fits, kept.to_float()), (1, plain.clone()));
        // A fit that fails (here: no epochs) is refitted, and the kept one is the lowest loss.
        let no_epochs = |c: &mut Classifier, r: &mut ChaCha8Rng| {
            let steps = c.train_epochs(&pos, &neg, 0, r).steps;
            (steps, neg.clone())
        };
        let mut failed = fresh(3);
        let before = balanced_bce(&failed.to_float(), &pos, &neg);
        let mut r = rng::stream(3, 1);
        let mut calls = 0;
        let (_, _, fits) = refit_if_failed(&mut failed, 4, 0.0, &pos, &mut r, |c, r| {
            calls += 1;
            if calls == 1 {
                no_epochs(c, r)
            } else {
                fit(c, r)
            }
        });
        assert_eq!(fits, 4);
        let after = balanced_bce(&failed.to_float(), &pos, &neg);
        assert!(
            after < before && after < 0.5 * SEPARATES_NOTHING,
            "{before} -> {after}"
        );
        // The run's stream is where the first fit left it: the side streams do not advance it.
        let mut r1 = rng::stream(3, 1);
        no_epochs(&mut fresh(3), &mut r1);
        assert_eq!(r.get_word_pos(), r1.get_word_pos());
    }
}
