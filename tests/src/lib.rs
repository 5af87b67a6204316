//! Shared helpers of the cross-crate integration tests (`tests/tests/`).

use pucl_trainer::config::TrainConfig;
use pucl_trainer::demos::Demonstrations;
use pucl_trainer::env::Environment;
use pucl_trainer::trajectory::Trajectory;

/// Scripted Point-Circle demonstrations: clockwise pure pursuit of the radius-10 circle with x clamped
/// to ±5 (a "stadium" that respects the true constraint |x| < 6), from `n` fixed starts, at `speed`
/// (a slow demonstrator is easy to beat, so that a tiny policy budget already yields unlabeled data).
pub fn scripted_circle_demos(
    env: &dyn Environment,
    n: usize,
    len: usize,
    speed: f32,
) -> Demonstrations {
    let trajectories = (0..n)
        .map(|k| {
            let a = k as f32 * 2.399; // golden-angle spread of the starts
            let start = vec![4.0 * a.cos(), 4.0 * a.sin(), a];
            let mut state = start.clone();
            let mut actions = Vec::with_capacity(len);
            for _ in 0..len {
                let action = stadium_action(&state, speed);
                state = env.step(&state, &action).next;
                actions.push(action);
            }
            Trajectory::simulate(env, &start, &actions)
        })
        .collect();
    Demonstrations {
        env: env.name().to_string(),
        trajectories,
    }
}

fn stadium_action(s: &[f32], speed: f32) -> Vec<f32> {
    let (x, y, psi) = (s[0], s[1], s[2]);
    let theta = y.atan2(x) - 0.35; // a point ahead, clockwise
    let (tx, ty) = ((10.0 * theta.cos()).clamp(-5.0, 5.0), 10.0 * theta.sin());
    let want = (ty - y).atan2(tx - x);
    let mut turn = want - psi;
    while turn > std::f32::consts::PI {
        turn -= 2.0 * std::f32::consts::PI;
    }
    while turn < -std::f32::consts::PI {
        turn += 2.0 * std::f32::consts::PI;
    }
    vec![speed, turn.clamp(-0.25, 0.25)]
}

/// The built-in Point-Circle configuration cut down to a budget of seconds.
pub fn tiny_circle_config(iterations: usize) -> TrainConfig {
    let text = pucl_trainer::config::builtin_text("point-circle").expect("built-in config");
    let overrides: Vec<String> = [
        format!("iterations={iterations}"),
        "policy_timesteps=16384".into(),
        "ppo.n_envs=8".into(),
        "ppo.n_steps=256".into(),
        "ppo.update_epochs=2".into(),
        "classifier.epochs=3".into(),
        "eval_episodes=4".into(),
        "conservative.members=3".into(),
        "conservative.distil_samples=2000".into(),
        "conservative.student_epochs=3".into(),
        // One small round of the policy trained against the verdict (evaluation only).
        "conservative.policy_timesteps=2048".into(),
        "seed=11".into(),
    ]
    .into();
    TrainConfig::parse(text, "(tiny)", &overrides).expect("valid overrides")
}
