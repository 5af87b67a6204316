//! The binary-classification baselines BC (`d = 0.5`) and BC2 (`d = 0.2`): demonstrations against
//! every state the policy visited, with no policy filter, no memory and no label-frequency shift.

use rand_chacha::ChaCha8Rng;

use super::{updated, ConstraintLearner, LearnerState, Method, UpdateInput, UpdateOutput};
use crate::pu::{Classifier, FloatMlp};

/// Plain BCE, demonstrations vs all samples, with a fixed threshold.
#[derive(Clone, Copy, Debug)]
pub struct Bc {
    /// [`Method::Bc`] or [`Method::Bc2`].
    pub method: Method,
    /// The fixed decision threshold.
    pub d: f32,
}

impl ConstraintLearner for Bc {
    fn method(&self) -> Method {
        self.method
    }

    fn update(
        &self,
        classifier: &mut Classifier,
        zeta: &FloatMlp,
        _state: &mut LearnerState,
        input: &UpdateInput<'_>,
        rng: &mut ChaCha8Rng,
    ) -> UpdateOutput {
        let negatives: Vec<Vec<f32>> = input
            .samples
            .iter()
            .flat_map(|t| t.states.iter().cloned())
            .collect();
        let stats = classifier.train(input.demo_states, &negatives, rng);
        let zeta = updated(classifier, zeta, &stats);
        UpdateOutput {
            zeta,
            f: 2.0 * self.d,
            d: self.d,
            used_trajectories: input.samples.len(),
            negative_states: negatives.len(),
            negatives,
            stats,
        }
    }

    fn threshold(&self, _zeta: &FloatMlp, _demo_states: &[Vec<f32>]) -> (f32, f32) {
        (2.0 * self.d, self.d)
    }
}
