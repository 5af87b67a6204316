//! int8 vs f32: the documented logit error bound holds, verdicts agree beyond it, and agree on ≥ 99% of
//! random states.

mod common;

use common::random_mlp::{RandomMlp, Rng};
use proptest::prelude::*;
use pucl_core::ConstraintModel;

struct Pair {
    int8: Vec<u8>,
    f32: Vec<u8>,
    half_width: f32,
    state_dim: usize,
}

fn pair(seed: u64, state_dim: usize, widths: &[usize], slope: f32, threshold: f32) -> Pair {
    let mlp = RandomMlp::new(seed, state_dim, widths, slope, threshold);
    let (int8, f32) = mlp.encode(&mlp.calibration(seed ^ 0xABCD, 500));
    Pair {
        int8,
        f32,
        half_width: mlp.half_width,
        state_dim,
    }
}

/// Like [`pair`], with the threshold `d` put at the median logit of the float model over the box, so
/// that the decision boundary crosses the box (about half the states feasible).
fn crossing_pair(seed: u64, state_dim: usize, widths: &[usize], slope: f32) -> Pair {
    let probe = pair(seed, state_dim, widths, slope, 0.5);
    let f = ConstraintModel::from_bytes(&probe.f32).unwrap();
    let mut rng = Rng(seed ^ 0x5EED);
    let mut logits: Vec<f32> = (0..2001)
        .map(|_| {
            let s: Vec<f32> = (0..state_dim)
                .map(|_| rng.uniform(-probe.half_width, probe.half_width))
                .collect();
            f.logit(&s).unwrap()
        })
        .collect();
    logits.sort_by(f32::total_cmp);
    let d = (1.0 / (1.0 + (-logits[1000]).exp())).clamp(0.02, 0.98);
    pair(seed, state_dim, widths, slope, d)
}

fn pairs() -> Vec<Pair> {
    vec![
        pair(1, 3, &[16, 16], 0.01, 0.3),
        pair(2, 3, &[16, 16], 0.2, 0.5),
        crossing_pair(3, 2, &[4], 0.0),
        crossing_pair(4, 2, &[16, 16], 0.1),
        pair(5, 4, &[32, 16, 8], 0.05, 0.6),
        // The widest single hidden layer that fits the int8 scratch: ⌈3⌉₄ + 60 = MAX_SCRATCH = 64.
        pair(6, 3, &[60], 0.01, 0.4),
    ]
}

/// Checks one state; returns (verdicts agree, |logit| margin exceeds the bound).
fn check_state(q: &ConstraintModel<'_>, f: &ConstraintModel<'_>, s: &[f32]) -> (bool, bool) {
    assert!(q.in_calibrated_range(s));
    let bound = q.logit_error_bound().unwrap();
    let lf = f.logit(s).unwrap();
    let lq = q.logit(s).unwrap();
    assert!(
        (lq - lf).abs() <= bound * 1.0001 + 1e-5,
        "|{lq} - {lf}| > bound {bound} at {s:?}"
    );
    let agree = q.is_feasible(s) == f.is_feasible(s);
    let beyond = (lf - f.logit_threshold()).abs() > bound;
    if beyond {
        assert!(
            agree,
            "verdicts differ beyond the bound at {s:?}: logit {lf}, threshold {}",
            f.logit_threshold()
        );
    }
    // The integer compare is the float compare of the int8 logit.
    let acc = q.accumulator(s).unwrap().unwrap();
    assert_eq!(q.is_feasible(s), acc >= q.threshold_int().unwrap());
    (agree, beyond)
}

#[test]
fn agreement_rate_on_random_states() {
    let mut rng = Rng(99);
    let mut rates = Vec::new();
    let mut feasible_fractions = Vec::new();
    for (k, p) in pairs().iter().enumerate() {
        let q = ConstraintModel::from_bytes(&p.int8).unwrap();
        let f = ConstraintModel::from_bytes(&p.f32).unwrap();
        let n = 20_000;
        let (mut agree, mut beyond, mut feasible) = (0, 0, 0);
        let mut worst = 0.0f32;
        let mut s = vec![0.0f32; p.state_dim];
        for _ in 0..n {
            for v in s.iter_mut() {
                *v = rng.uniform(-p.half_width, p.half_width);
            }
            let (a, b) = check_state(&q, &f, &s);
            agree += a as usize;
            beyond += b as usize;
            feasible += f.is_feasible(&s) as usize;
            worst = worst.max((q.logit(&s).unwrap() - f.logit(&s).unwrap()).abs());
        }
        let rate = agree as f64 / n as f64;
        eprintln!(
            "model {k}: agreement {:.4}% ({agree}/{n}), beyond bound {:.2}%, feasible {:.1}%, bound {:.4}, worst |Δlogit| {worst:.4}",
            100.0 * rate,
            100.0 * beyond as f64 / n as f64,
            100.0 * feasible as f64 / n as f64,
            q.logit_error_bound().unwrap()
        );
        assert!(worst <= q.logit_error_bound().unwrap());
        rates.push(rate);
        feasible_fractions.push(feasible as f64 / n as f64);
    }
    // Every model, including the generic He-initialised nets whose logits stay within about ±1 of the
    // threshold over the whole box, agrees on ≥ 99% of the states (measured ≥ 99.5%, see the output);
    // the decision boundary of models 2 and 3 is put through the box (≈ half the states feasible).
    assert!(
        rates.iter().all(|&r| r >= 0.99),
        "agreement rates {rates:?}"
    );
    assert!(
        feasible_fractions[2..4]
            .iter()
            .all(|&f| (0.2..=0.8).contains(&f)),
        "models 2 and 3 must have their boundary inside the box: {feasible_fractions:?}"
    );
}

#[test]
fn circle_model_agreement_and_true_constraint() {
    let q_bytes = common::circle::encode_int8();
    let f_bytes = common::circle::encode_f32();
    let q = ConstraintModel::from_bytes(&q_bytes).unwrap();
    let f = ConstraintModel::from_bytes(&f_bytes).unwrap();
    let bound = q.logit_error_bound().unwrap();
    let (mut agree, mut total, mut both_true) = (0usize, 0usize, 0usize);
    for s in common::circle::calibration() {
        let (a, _) = check_state(&q, &f, &s);
        agree += a as usize;
        total += 1;
        let truth = !pucl_core::robot::circle::infeasible(s[0], s[1]);
        assert_eq!(
            f.is_feasible(&s),
            truth,
            "f32 model vs true constraint at {s:?}"
        );
        // The int8 model can only err within bound / slope (2.25 per unit x) of its boundary x = ±5.95,
        // and only on the safe side of the true boundary x = ±6.
        if q.is_feasible(&s) != truth {
            assert!(
                !q.is_feasible(&s),
                "int8 model feasible where the truth is not at {s:?}"
            );
            assert!(
                (s[0].abs() - common::circle::BOUNDARY).abs() <= bound / 2.25,
                "int8 error far from the boundary at {s:?}"
            );
        } else {
            both_true += 1;
        }
    }
    let rate = agree as f64 / total as f64;
    eprintln!(
        "circle: int8/f32 agreement {:.4}% on {total} grid states, int8 vs truth {:.4}%",
        100.0 * rate,
        100.0 * both_true as f64 / total as f64
    );
    assert!(rate >= 0.99);
    assert!(q.is_feasible(&[5.9, 0.0, 0.0]) && !q.is_feasible(&[6.1, 0.0, 0.0]));
    assert!(q.is_feasible(&[-5.9, 3.0, 0.0]) && !q.is_feasible(&[-6.1, -3.0, 0.0]));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(3000))]

    #[test]
    fn verdicts_agree_beyond_the_bound(which in 0usize..6, u in proptest::collection::vec(-1.0f32..=1.0, 4)) {
        thread_local!(static PAIRS: Vec<Pair> = pairs());
        PAIRS.with(|ps| {
            let p = &ps[which];
            let q = ConstraintModel::from_bytes(&p.int8).unwrap();
            let f = ConstraintModel::from_bytes(&p.f32).unwrap();
            let s: Vec<f32> = u[..p.state_dim].iter().map(|v| v * p.half_width).collect();
            check_state(&q, &f, &s);
        });
    }

    #[test]
    fn random_networks_respect_their_bound(seed in 10u64..10_000, slope in 0.0f32..=1.0, d in 0.05f32..0.95,
                                           states in proptest::collection::vec(proptest::collection::vec(-1.0f32..=1.0, 3), 20)) {
        let p = pair(seed, 3, &[16, 16], slope, d);
        let q = ConstraintModel::from_bytes(&p.int8).unwrap();
        let f = ConstraintModel::from_bytes(&p.f32).unwrap();
        for u in states {
            let s: Vec<f32> = u.iter().map(|v| v * p.half_width).collect();
            check_state(&q, &f, &s);
        }
    }
}
