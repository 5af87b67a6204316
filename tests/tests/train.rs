//! Trainer → `.pucl` file → `pucl-core`: a small PU run exports a model that the no_std runtime loads and
//! agrees with; a run killed after an iteration and resumed ends where an uninterrupted run ends.

use pucl_core::ConstraintModel;
use pucl_tests::{scripted_circle_demos, tiny_circle_config};
use pucl_trainer::env::{by_name, Variant};
use pucl_trainer::export;
use pucl_trainer::pu::threshold;
use pucl_trainer::train::Trainer;

#[test]
fn exported_model_matches_the_float_classifier_on_the_grid() {
    let env = by_name("point-circle", Variant::Code).unwrap();
    let demos = scripted_circle_demos(env.as_ref(), 6, 150, 0.05);
    let demo_return = demos.mean_return();
    let mut trainer = Trainer::new(tiny_circle_config(2), env.as_ref(), demos).unwrap();
    while !trainer.finished() {
        trainer.step();
    }
    let st = &trainer.state;
    assert!(
        st.trained,
        "the constraint was never updated (demo return {demo_return}): {:?}",
        st.log
    );
    let calibration: Vec<Vec<f32>> = trainer
        .demo_states()
        .iter()
        .chain(&st.last_samples)
        .cloned()
        .collect();
    let exported = export::encode(&st.zeta, st.d, None, env.as_ref(), &calibration, 11).unwrap();
    let model =
        ConstraintModel::from_bytes(&exported.int8).expect("the exported file loads in pucl-core");
    assert_eq!(model.env(), "point-circle");
    assert_eq!(model.threshold(), st.d);
    let bound = model
        .logit_error_bound()
        .expect("an int8 model has an error bound");
    let logit_d = (st.d / (1.0 - st.d)).ln();
    let grid = trainer.grid().unwrap();
    let mut disagreements = 0;
    for i in 0..grid.len() {
        let s = grid.point(i);
        let float_feasible = !threshold::is_infeasible(st.zeta.zeta(&s), st.d);
        if model.is_feasible(&s) != float_feasible {
            disagreements += 1;
            let margin = (st.zeta.logit(&s) - logit_d).abs();
            assert!(
                margin <= bound,
                "verdicts differ at {s:?} although |logit − logit(d)| = {margin} > bound {bound}"
            );
        }
    }
    assert_eq!(exported.report.disagreements_outside_bound, 0);
    assert!(
        (1.0 - disagreements as f32 / grid.len() as f32 - exported.report.agreement).abs() < 1e-6
    );
    // The f32 variant is the float classifier itself.
    let f32_model = ConstraintModel::from_bytes(&exported.f32).unwrap();
    for i in (0..grid.len()).step_by(97) {
        let s = grid.point(i);
        assert!((f32_model.logit(&s).unwrap() - st.zeta.logit(&s)).abs() < 1e-4);
    }
}

#[test]
fn a_resumed_run_ends_in_the_same_state_as_an_uninterrupted_one() {
    let env = by_name("point-circle", Variant::Code).unwrap();
    let demos = scripted_circle_demos(env.as_ref(), 4, 120, 0.05);
    let config = tiny_circle_config(3);

    let mut straight = Trainer::new(config.clone(), env.as_ref(), demos.clone()).unwrap();
    while !straight.finished() {
        straight.step();
    }

    let dir = tempfile::tempdir().unwrap();
    {
        let mut killed = Trainer::new(config, env.as_ref(), demos.clone()).unwrap();
        killed.step();
        killed.save_checkpoint(dir.path()).unwrap();
        // Dropped here: the process "dies" after its first iteration.
    }
    let mut resumed = Trainer::resume(dir.path(), env.as_ref(), demos).unwrap();
    assert_eq!(resumed.state.iteration, 1);
    while !resumed.finished() {
        resumed.step();
        resumed.save_checkpoint(dir.path()).unwrap();
    }

    let (a, b) = (&straight.state, &resumed.state);
    assert_eq!(a.zeta, b.zeta, "ζθ differs");
    assert_eq!((a.d, a.f, a.trained), (b.d, b.f, b.trained));
    assert_eq!(a.learner, b.learner, "memory differs");
    assert_eq!(a.last_samples, b.last_samples, "policy samples differ");
    let strip = |log: &[pucl_trainer::train::IterationLog]| {
        log.iter()
            .map(|r| pucl_trainer::train::IterationLog {
                seconds: 0.0,
                ..r.clone()
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(strip(&a.log), strip(&b.log));
    let calib = a.last_samples.clone();
    let ea = export::encode(&a.zeta, a.d, None, env.as_ref(), &calib, 11).unwrap();
    let eb = export::encode(&b.zeta, b.d, None, env.as_ref(), &calib, 11).unwrap();
    assert_eq!(ea.int8, eb.int8, "the model files differ");
}
