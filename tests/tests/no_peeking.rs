//! No peeking, proven: training, calibration and export never read the true constraint. The same small
//! run is trained three times — with the real Point-Circle, with a copy whose `true_cost` knows nothing,
//! and with a copy whose "true" constraint is wrong — and the exported `.pucl` files (int8 and f32) must
//! be byte-identical. Only the evaluation figures (IoU, violation) may differ.

use pucl_tests::{scripted_circle_demos, tiny_circle_config};
use pucl_trainer::env::{by_name, Environment, Grid, StepResult, Variant};
use pucl_trainer::job;
use pucl_trainer::learners::Method;
use pucl_trainer::train::Trainer;
use rand::Rng;

/// What the wrapper says about the true constraint.
#[derive(Clone, Copy)]
enum Truth {
    /// `true_cost` returns `None`.
    Unknown,
    /// A wrong constraint: infeasible iff y > 0.
    Wrong,
}

/// The real environment with its true constraint hidden or replaced.
struct Blind<'a> {
    inner: &'a dyn Environment,
    truth: Truth,
}

impl Environment for Blind<'_> {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn state_dim(&self) -> usize {
        self.inner.state_dim()
    }
    fn action_dim(&self) -> usize {
        self.inner.action_dim()
    }
    fn state_names(&self) -> Vec<String> {
        self.inner.state_names()
    }
    fn action_names(&self) -> Vec<String> {
        self.inner.action_names()
    }
    fn action_low(&self) -> Vec<f32> {
        self.inner.action_low()
    }
    fn action_high(&self) -> Vec<f32> {
        self.inner.action_high()
    }
    fn episode_len(&self) -> usize {
        self.inner.episode_len()
    }
    fn reset(&self, rng: &mut dyn Rng) -> Vec<f32> {
        self.inner.reset(rng)
    }
    fn step(&self, state: &[f32], action: &[f32]) -> StepResult {
        self.inner.step(state, action)
    }
    fn step_batch(&self, states: &[f32], actions: &[f32]) -> Vec<StepResult> {
        self.inner.step_batch(states, actions)
    }
    fn true_cost(&self, state: &[f32]) -> Option<f32> {
        match self.truth {
            Truth::Unknown => None,
            Truth::Wrong => Some((state[1] > 0.0) as u8 as f32),
        }
    }
    fn constraint_inputs(&self) -> &[usize] {
        self.inner.constraint_inputs()
    }
    fn obs_dim(&self) -> usize {
        self.inner.obs_dim()
    }
    fn observation(&self, state: &[f32], out: &mut Vec<f32>) {
        self.inner.observation(state, out)
    }
    fn grid(&self) -> Option<Grid> {
        // The same points, labelled by this wrapper's truth.
        self.inner.grid().map(|g| Grid::new(self, g.axes, g.base))
    }
}

/// Trains the tiny run with `method` on `env` (with `vote − 1` peers beside it, as `pucl train` does)
/// and returns the exported int8 and f32 files and the log's IoUs.
fn train_and_export(
    env: &dyn Environment,
    method: Method,
    vote: usize,
) -> (Vec<u8>, Vec<u8>, Vec<f32>) {
    let real = by_name("point-circle", Variant::Code).unwrap();
    let demos = scripted_circle_demos(real.as_ref(), 6, 150, 0.05);
    let mut config = tiny_circle_config(2).with_method(method);
    config.vote = vote;
    let peer_dir = tempfile::tempdir().unwrap();
    let peers =
        pucl_trainer::vote::train_peers(&config, env, &demos, peer_dir.path(), None, &|_| {})
            .unwrap()
            .expect("the peers finish");
    assert_eq!(peers.len(), vote - 1);
    let mut trainer = Trainer::new(config, env, demos).unwrap();
    while !trainer.finished() {
        trainer.step();
    }
    let st = &trainer.state;
    assert!(
        st.trained,
        "{method}: the constraint was never updated: {:?}",
        st.log
    );
    // Exactly what `pucl train` exports: the conservative verdict (members, calibration on held-out
    // demonstrations, distillation) when the learner has negatives, else the plain ζθ.
    let export = job::export_run(&trainer, &peers).unwrap();
    assert!(
        export.verdict.is_some(),
        "{method}: the default export is the conservative verdict"
    );
    let exported = export.exported;
    (
        exported.int8,
        exported.f32,
        st.log.iter().map(|r| r.iou).collect(),
    )
}

#[test]
fn the_exported_model_does_not_depend_on_the_true_constraint() {
    let real = by_name("point-circle", Variant::Code).unwrap();
    // The paper's learner, this project's, and this project's with a vote of three runs.
    for (method, vote) in [(Method::Pucl, 1), (Method::Pu, 1), (Method::Pucl, 3)] {
        let (int8, f32_file, iou) = train_and_export(real.as_ref(), method, vote);
        for truth in [Truth::Unknown, Truth::Wrong] {
            let blind = Blind {
                inner: real.as_ref(),
                truth,
            };
            let (int8_b, f32_b, iou_b) = train_and_export(&blind, method, vote);
            assert_eq!(
                int8, int8_b,
                "{method}: the int8 model changed with the true constraint"
            );
            assert_eq!(
                f32_file, f32_b,
                "{method}: the f32 model changed with the true constraint"
            );
            // The evaluation did see the difference (so the wrapper really changed the truth).
            assert_ne!(
                iou.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                iou_b.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                "{method}: evaluation did not change"
            );
        }
    }
}
