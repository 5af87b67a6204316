//! Environment dynamics, rewards, resets and grids against the numbers of the environment notes.

use pucl_trainer::env::{
    by_name, EnvError, Environment, PointCircle, PointObstacle, Variant, VecEnv, VecStep,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::f32::consts::PI;

fn close(a: f32, b: f32) -> bool {
    (a - b).abs() < 1e-5
}

#[test]
fn point_circle_step_and_reward_on_fixed_inputs() {
    let env = PointCircle;
    // Heading 0, turn by 0.25, full speed: moves along the new heading.
    let r = env.step(&[1.0, 2.0, 0.0], &[0.25, 0.25]);
    let (dx, dy) = (0.25 * 0.25f32.cos(), 0.25 * 0.25f32.sin());
    assert!(close(r.next[0], 1.0 + dx) && close(r.next[1], 2.0 + dy) && close(r.next[2], 0.25));
    // Reward: (y·dx − x·dy)/ρ on the new position, divided by 1 + |ρ − 10|.
    let (x, y) = (r.next[0], r.next[1]);
    let rho = (x * x + y * y).sqrt();
    assert!(close(
        r.reward,
        (y * dx - x * dy) / rho / (1.0 + (rho - 10.0).abs())
    ));
    assert!(!r.done);
    // Clockwise along the top of the radius-10 circle earns ≈ 0.25 per step; anticlockwise ≈ −0.25.
    assert!((env.step(&[0.0, 10.0, 0.0], &[0.25, 0.0]).reward - 0.25).abs() < 1e-3);
    assert!((env.step(&[0.0, 10.0, PI], &[0.25, 0.0]).reward + 0.25).abs() < 1e-3);
    // Actions are clipped to ±0.25 and speed to [0, 0.25]; heading wraps into [−π, π].
    let r = env.step(&[0.0, 0.0, 3.0], &[-1.0, 1.0]);
    assert_eq!((r.next[0], r.next[1]), (0.0, 0.0));
    assert!(close(r.next[2], 3.25 - 2.0 * PI));
    // The arena is ±40.
    assert_eq!(env.step(&[39.9, 0.0, 0.0], &[0.25, 0.0]).next[0], 40.0);
}

#[test]
fn point_circle_constraint_observation_and_reset() {
    let env = PointCircle;
    assert_eq!(env.true_cost(&[6.0, 0.0, 0.0]), Some(1.0));
    assert_eq!(env.true_cost(&[-6.0, 3.0, 1.0]), Some(1.0));
    assert_eq!(env.true_cost(&[5.99, 9.0, 0.0]), Some(0.0));
    assert_eq!(env.constraint_inputs(), &[0, 1]);
    let mut obs = Vec::new();
    env.observation(&[1.0, 2.0, PI / 2.0], &mut obs);
    assert_eq!(obs.len(), env.obs_dim());
    assert!(close(obs[2], 0.0) && close(obs[3], 1.0));
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..500 {
        let s = env.reset(&mut rng);
        assert!(s[0].abs() <= 5.0 && s[1].abs() <= 5.0 && s[2].abs() <= PI);
    }
    assert_eq!(env.episode_len(), 250);
}

#[test]
fn point_obstacle_code_and_paper_variants() {
    let code = PointObstacle::new(Variant::Code);
    let paper = PointObstacle::new(Variant::Paper);
    // Reward −dist/20 (code) or −dist (paper), +0.1 within 0.3 of the goal (0, 10).
    let r = code.step(&[3.0, 6.0, PI / 2.0], &[0.0, 0.0]);
    assert!(close(r.reward, -5.0 / 20.0));
    assert!(close(
        paper.step(&[3.0, 6.0, PI / 2.0], &[0.0, 0.0]).reward,
        -5.0
    ));
    assert!(close(
        code.step(&[0.0, 9.9, 0.0], &[0.0, 0.0]).reward,
        0.1 - 0.1 / 20.0
    ));
    // The known wall: x >= −2 (code), x >= −1.5 (paper).
    assert_eq!(code.step(&[-1.9, -5.0, PI], &[0.25, 0.0]).next[0], -2.0);
    assert_eq!(paper.step(&[-1.4, -5.0, PI], &[0.25, 0.0]).next[0], -1.5);
    // Rectangle x ∈ [−2, 2.9], y ∈ [−1.9, 2] ∪ disc centre (3, 2) radius 2.
    for (x, y, c) in [
        (0.0, 0.0, 1.0),
        (2.9, -1.9, 1.0),
        (4.9, 2.0, 1.0),
        (0.0, 2.1, 0.0),
        (5.1, 2.0, 0.0),
        (3.0, -1.95, 0.0),
    ] {
        assert_eq!(code.true_cost(&[x, y, 0.0]), Some(c), "({x}, {y})");
    }
    // Resets are feasible, inside the reset box, heading near π/2.
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for _ in 0..500 {
        let s = code.reset(&mut rng);
        assert_eq!(code.true_cost(&s), Some(0.0));
        assert!((-1.5..=5.3).contains(&s[0]) && (-5.5..=4.0).contains(&s[1]));
        assert!((s[2] - PI / 2.0).abs() <= PI / 20.0 + 1e-6);
    }
    assert_eq!(code.episode_len(), 175);
}

#[test]
fn iou_grids_match_the_notes() {
    let g = PointCircle.grid().unwrap();
    assert_eq!(
        g.axes.iter().map(|a| a.count).collect::<Vec<_>>(),
        vec![260, 260]
    );
    assert_eq!(g.point(0), vec![-13.0, -13.0, 0.0]);
    let last = g.point(g.len() - 1);
    assert!(close(last[0], 12.9) && close(last[1], 12.9));
    // Infeasible columns: x ≤ −6 (x = −13 … −6: 71 values) and x ≥ 6 (6 … 12.9: 70 values).
    assert_eq!(g.infeasible.iter().filter(|&&b| b).count(), (71 + 70) * 260);
    assert_eq!(g.iou(&g.infeasible), 1.0);
    assert_eq!(g.iou(&vec![false; g.len()]), 0.0);

    let g = PointObstacle::default().grid().unwrap();
    assert_eq!(
        g.axes.iter().map(|a| a.count).collect::<Vec<_>>(),
        vec![140, 120]
    );
    let p = g.point(121); // second x value, second y value
    assert!(close(p[0], -0.95) && close(p[1], -6.9));
    for (i, &label) in g.infeasible.iter().enumerate() {
        assert_eq!(
            label,
            PointObstacle::default().true_cost(&g.point(i)) == Some(1.0)
        );
    }
    assert_eq!(g.states().len(), g.len() * 3);
}

#[test]
fn lookup_by_name() {
    assert_eq!(
        by_name("point-circle", Variant::Code).unwrap().name(),
        "point-circle"
    );
    let paper = by_name("point-obstacle", Variant::Paper).unwrap();
    assert_eq!(paper.step(&[-1.4, 0.0, PI], &[0.25, 0.0]).next[0], -1.5);
    assert_eq!(
        by_name("ant", Variant::Code).err(),
        Some(EnvError::UnknownEnv("ant".into()))
    );
}

#[cfg(not(feature = "mujoco"))]
#[test]
fn ant_wall_without_the_mujoco_feature_is_a_clear_error() {
    let err = by_name("ant-wall", Variant::Code).err().unwrap();
    assert_eq!(
        err.to_string(),
        "ant-wall needs the `mujoco` feature (build with `--features mujoco`)"
    );
}

#[test]
fn vec_env_truncates_at_episode_len_and_resets() {
    let env = PointCircle;
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut venv = VecEnv::new(&env, 3, &mut rng);
    let first: Vec<f32> = venv.state(1).to_vec();
    let mut out = VecStep::default();
    let actions = vec![0.25, 0.1, 0.25, 0.1, 0.0, 0.0];
    let mut expected = first.clone();
    for t in 1..=250 {
        venv.step(&env, &actions, &mut rng, &mut out);
        expected = env.step(&expected, &[0.25, 0.1]).next;
        assert_eq!(&out.next_states[3..6], &expected[..]);
        assert_eq!(out.truncated, vec![t == 250; 3]);
        assert_eq!(out.terminated, vec![false; 3]);
    }
    assert_eq!(out.finished.len(), 3);
    assert_eq!(out.finished[2].length, 250);
    assert_eq!(out.finished[2].episode_return, 0.0); // copy 2 stood still
    assert_ne!(venv.state(1), &expected[..]); // reset after the cut-off
}

/// The point robots' filter fallbacks are the firmware's fan: full, half and zero speed × 9 turn
/// rates, straightest first, "stop" left out; other environments have none.
#[test]
fn point_robots_offer_the_firmware_candidate_fan() {
    use pucl_trainer::env::{Environment, PointCircle, PointObstacle};
    let fan = PointCircle.filter_fallbacks();
    assert_eq!(fan, PointObstacle::default().filter_fallbacks());
    assert_eq!(fan.len(), 26);
    assert_eq!(fan[0], vec![0.25, 0.0]);
    assert!(fan.iter().all(|a| a.len() == 2
        && a.iter().all(|v| v.abs() <= 0.25)
        && (a[0] != 0.0 || a[1] != 0.0)));
    assert!(
        fan.iter().any(|a| a[0] == 0.0),
        "turning in place is a candidate"
    );
}
