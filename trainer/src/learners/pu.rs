//! The paper's learner: PU learning on the trajectories that pass the policy filter, with (or, for
//! the ablation, without) constraint memory replay. The ideas themselves live in [`crate::pu`].

use rand_chacha::ChaCha8Rng;

use super::{
    pu_threshold, updated, ConstraintLearner, LearnerState, Method, UpdateInput, UpdateOutput,
};
use crate::pu::{policy_filter, Classifier, FloatMlp, PuConfig};

/// PU learning (`memory: true`: the method; `false`: the no-memory ablation).
#[derive(Clone, Debug)]
pub struct Pu {
    /// α, f and N_m.
    pub config: PuConfig,
    /// Constraint memory replay on or off.
    pub memory: bool,
}

impl ConstraintLearner for Pu {
    fn method(&self) -> Method {
        if self.memory {
            Method::Pu
        } else {
            Method::PuNoMemory
        }
    }

    fn update(
        &self,
        classifier: &mut Classifier,
        zeta: &FloatMlp,
        state: &mut LearnerState,
        input: &UpdateInput<'_>,
        rng: &mut ChaCha8Rng,
    ) -> UpdateOutput {
        let returns: Vec<f32> = input.samples.iter().map(|t| t.episode_return).collect();
        let passing = policy_filter::passing(
            &returns,
            input.demo_of,
            input.demo_returns,
            self.config.alpha,
        );
        let unlabeled: Vec<Vec<f32>> = passing
            .iter()
            .flat_map(|&i| input.samples[i].states.iter().cloned())
            .collect();

        // Demonstrations vs unlabeled ∪ memory. An iteration whose samples all fail the filter brings
        // no unlabeled data and leaves ζθ as it is (retraining on the memory alone would only drift).
        let mut negatives = unlabeled.clone();
        if self.memory && !unlabeled.is_empty() {
            negatives.extend(state.memory.states().iter().cloned());
        }
        let stats = classifier.train(input.demo_states, &negatives, rng);
        let zeta = updated(classifier, zeta, &stats);
        let (f, d) = self.threshold(&zeta, input.demo_states);

        // Memory replay: the lowest-ζ 1/N_m of this iteration's infeasible states.
        if self.memory {
            let zetas = zeta.zetas(&unlabeled);
            state.memory.add_iteration(
                input.iteration,
                &unlabeled,
                &zetas,
                d,
                self.config.memory_fraction,
            );
        }
        UpdateOutput {
            zeta,
            f,
            d,
            used_trajectories: passing.len(),
            negative_states: negatives.len(),
            negatives,
            stats,
        }
    }

    fn threshold(&self, zeta: &FloatMlp, demo_states: &[Vec<f32>]) -> (f32, f32) {
        pu_threshold(&self.config.label_frequency, zeta, demo_states)
    }
}
