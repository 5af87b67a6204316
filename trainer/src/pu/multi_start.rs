//! ζθ's fit from several initialisations.
//!
//! Each constraint update fits a small non-convex network, warm-started from the previous update's.
//! Such a fit can end in a poor optimum — a `[4]`-unit network that separates nothing (balanced BCE
//! ≈ 2·ln 2), or one wall of two — and once there, a warm start keeps it: Point-Circle seed 9 of the
//! fixed-noise demonstrations fitted its first update to IoU 0.08 and never recovered, and
//! development seed 105 lost both walls at iteration 5 while the demonstrations and the circles it
//! trained on were as separable as at its first fit (`docs/results/README.md`, session 19). The cure
//! is the textbook one: fit from several initialisations and keep the fit with the lowest training
//! loss — a figure of the training data only (demonstrations and negatives), never of the true
//! constraint.
//!
//! The first candidate is the run's own (warm-started) classifier with the run's random stream, so
//! one start is exactly the fit without this module; the others are fresh networks whose weights and
//! minibatch order come from side streams of the same seed, which do not advance the run's stream.
//! All candidates are scored on the first candidate's training set (the fresh ones may select other
//! negatives from a trajectory memory while they train).

use rand_chacha::ChaCha8Rng;

use super::classifier::{Classifier, FloatMlp};
use crate::rng;

/// Sub-streams of the candidates' random streams: candidate `k` of iteration `i` uses
/// `STREAM_BASE + i·STARTS_PER_ITERATION + k`.
const STREAM_BASE: u64 = 7_000_000;
/// Room for this many candidates per iteration in the sub-stream numbering.
const STARTS_PER_ITERATION: usize = 1_000;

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

/// Fits `classifier` with `fit` from `starts` initialisations (its own and `starts − 1` fresh ones)
/// and keeps the one whose [`balanced_bce`] on `positives` and the first candidate's negatives is
/// lowest (the earliest on ties); a fresh one replaces the first only when its loss is lower by at
/// least the fraction `min_gain` of the first's (the warm start carries what the data no longer
/// pins down). `fit` trains a classifier with the given random stream and returns
/// what the caller needs of the fit and the negatives it trained on last; the kept candidate's are
/// returned.
pub fn best_of<T>(
    classifier: &mut Classifier,
    starts: usize,
    min_gain: f32,
    positives: &[Vec<f32>],
    iteration: usize,
    rng: &mut ChaCha8Rng,
    mut fit: impl FnMut(&mut Classifier, &mut ChaCha8Rng) -> (T, Vec<Vec<f32>>),
) -> (T, Vec<Vec<f32>>) {
    let (mut best, mut best_negatives) = fit(classifier, rng);
    if starts <= 1 {
        return (best, best_negatives);
    }
    let scored = best_negatives.clone();
    let mut best_loss = balanced_bce(&classifier.to_float(), positives, &scored) * (1.0 - min_gain);
    for k in 1..starts {
        let stream = STREAM_BASE + (iteration * STARTS_PER_ITERATION + k) as u64;
        let mut side = rng::side_stream(rng, stream);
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
    (best, best_negatives)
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
    fn the_kept_fit_is_the_lowest_loss_and_one_start_is_the_plain_fit() {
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
        let fit =
            |c: &mut Classifier, r: &mut ChaCha8Rng| (c.train(&pos, &neg, r).steps, neg.clone());
        let mut one = fresh(3);
        let mut r = rng::stream(3, 1);
        best_of(&mut one, 1, 0.0, &pos, 0, &mut r, fit);
        assert_eq!(one.to_float(), plain);
        let loss1 = balanced_bce(&plain, &pos, &neg);
        let mut five = fresh(3);
        let mut r5 = rng::stream(3, 1);
        let (steps, _) = best_of(&mut five, 5, 0.0, &pos, 0, &mut r5, fit);
        assert!(steps > 0);
        assert!(balanced_bce(&five.to_float(), &pos, &neg) <= loss1);
        // The run's stream is where one start leaves it: the side streams do not advance it.
        assert_eq!(RngPos::of(&r5), RngPos::of(&r));
    }

    #[derive(Debug, PartialEq)]
    struct RngPos(u128);
    impl RngPos {
        fn of(r: &ChaCha8Rng) -> Self {
            RngPos(r.get_word_pos())
        }
    }
}
