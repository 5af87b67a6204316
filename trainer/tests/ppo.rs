//! PPO-penalty: learning on small tasks, the penalty, determinism and exact resumption.

use burn::module::Module;
use burn::tensor::{Tensor, TensorData};
use pucl_trainer::cost::{Cost, NoCost, TrueCost};
use pucl_trainer::env::{Environment, PointCircle, StepResult};
use pucl_trainer::ppo::{clip_grad_norm, ActorCritic};
use pucl_trainer::{backend, Ppo, PpoConfig};
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A user-defined task: a point on a line, `x' = clamp(x + 0.1·a)`, rewarded for moving right;
/// its true cost marks `x > 0.3` infeasible.
struct Line;

impl Environment for Line {
    fn name(&self) -> &str {
        "line"
    }
    fn state_dim(&self) -> usize {
        1
    }
    fn action_dim(&self) -> usize {
        1
    }
    fn state_names(&self) -> Vec<String> {
        vec!["x".into()]
    }
    fn action_names(&self) -> Vec<String> {
        vec!["a".into()]
    }
    fn action_low(&self) -> Vec<f32> {
        vec![-1.0]
    }
    fn action_high(&self) -> Vec<f32> {
        vec![1.0]
    }
    fn episode_len(&self) -> usize {
        20
    }
    fn reset(&self, rng: &mut dyn Rng) -> Vec<f32> {
        vec![rng.random_range(-1.0..0.0)]
    }
    fn step(&self, state: &[f32], action: &[f32]) -> StepResult {
        let a = action[0].clamp(-1.0, 1.0);
        StepResult {
            next: vec![(state[0] + 0.1 * a).clamp(-1.0, 1.0)],
            reward: a,
            done: false,
        }
    }
    fn true_cost(&self, state: &[f32]) -> Option<f32> {
        Some((state[0] > 0.3) as u8 as f32)
    }
    fn constraint_inputs(&self) -> &[usize] {
        &[0]
    }
}

fn small_config() -> PpoConfig {
    PpoConfig {
        n_envs: 8,
        n_steps: 40,
        minibatch_size: 80,
        update_epochs: 4,
        learning_rate: 3e-3,
        ..Default::default()
    }
}

fn starts() -> Vec<Vec<f32>> {
    (0..8).map(|i| vec![-1.0 + i as f32 * 0.125]).collect()
}

fn mean_return(agent: &Ppo, env: &dyn Environment) -> f32 {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let t = agent.rollout(env, &starts(), env.episode_len(), true, &mut rng);
    t.iter().map(|t| t.episode_return).sum::<f32>() / t.len() as f32
}

#[test]
fn ppo_improves_return_on_a_simple_task() {
    let env = Line;
    let mut agent = Ppo::new(small_config(), &env, 1);
    let before = mean_return(&agent, &env);
    let stats = agent.learn(&env, &NoCost, 16_000);
    let after = mean_return(&agent, &env);
    assert_eq!(stats.timesteps, 16_000);
    assert!(stats.episodes > 0 && stats.approx_kl.is_finite());
    // The best return is 20 (a = 1 throughout); the untrained policy's mean action is ≈ 0.
    assert!(before.abs() < 5.0, "before: {before}");
    assert!(after > 17.0, "after: {after} (before {before})");
}

#[test]
fn the_penalty_keeps_the_policy_out_of_costly_states() {
    let env = Line;
    let mut config = small_config();
    config.penalty_weight = 5.0;
    let mut agent = Ppo::new(config, &env, 2);
    agent.learn(&env, &TrueCost, 24_000);
    let (violating, finals) = line_visits(&agent);
    assert!(
        violating < 0.05,
        "{violating} of the visited states violate"
    );
    // It still moves right towards the boundary.
    assert!(finals.iter().all(|&x| x > 0.0), "{finals:?}");
}

/// The share of visited states of the deterministic policy on [`Line`] (from [`starts`]) that
/// violate `x > 0.3`, and where its episodes end.
fn line_visits(agent: &Ppo) -> (f32, Vec<f32>) {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let ts = agent.rollout(&Line, &starts(), 20, true, &mut rng);
    let visited: Vec<f32> = ts
        .iter()
        .flat_map(|t| t.states.iter().skip(1).map(|s| s[0]))
        .collect();
    let violating = visited.iter().filter(|&&x| x > 0.3).count() as f32 / visited.len() as f32;
    (violating, ts.iter().map(|t| t.final_state[0]).collect())
}

/// Costs every state the same as the true cost, through the `Cost` trait (a stand-in for ζθ).
struct Scaled(f32);
impl Cost for Scaled {
    fn cost(&self, env: &dyn Environment, states: &[f32]) -> Vec<f32> {
        TrueCost
            .cost(env, states)
            .into_iter()
            .map(|c| c * self.0)
            .collect()
    }
}

/// Every parameter value of the agent's networks.
fn values(agent: &Ppo) -> Vec<f32> {
    agent
        .model()
        .flat_params()
        .into_data()
        .try_into_vec::<f32>()
        .unwrap()
}

/// The agent's networks as burn's module record (parameter values and ids).
fn record(agent: &Ppo) -> Vec<u8> {
    agent
        .model()
        .clone()
        .into_record()
        .into_bytes()
        .unwrap()
        .to_vec()
}

#[test]
fn same_seed_same_training_different_seed_different() {
    let env = PointCircle;
    let config = PpoConfig {
        n_envs: 4,
        n_steps: 64,
        ..Default::default()
    };
    let run = |seed| {
        let mut agent = Ppo::new(config.clone(), &env, seed);
        let s1 = agent.learn(&env, &TrueCost, 512);
        let s2 = agent.learn(&env, &Scaled(2.0), 256);
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let t = agent.rollout(
            &env,
            &[vec![1.0, 2.0, 0.0], vec![-3.0, 0.5, 2.0]],
            30,
            false,
            &mut rng,
        );
        (
            s1.policy_loss,
            s2.value_loss,
            s2.total_timesteps,
            values(&agent),
            t,
        )
    };
    let (a, b) = std::thread::scope(|s| {
        let a = s.spawn(|| run(7));
        let b = s.spawn(|| run(7));
        (a.join().unwrap(), b.join().unwrap())
    });
    assert_eq!(a.2, 768);
    assert_eq!((a.0, a.1), (b.0, b.1));
    assert_eq!(a.3, b.3);
    assert_eq!(a.4, b.4);
    let c = run(8);
    assert_ne!(a.4, c.4);
}

#[test]
fn a_resumed_run_ends_in_the_same_state_as_an_uninterrupted_one() {
    let env = PointCircle;
    let config = PpoConfig {
        n_envs: 4,
        n_steps: 64,
        update_epochs: 2,
        ..Default::default()
    };
    let dir = tempfile::tempdir().unwrap();

    let mut straight = Ppo::new(config.clone(), &env, 11);
    straight.learn(&env, &TrueCost, 512);
    straight.save(dir.path()).unwrap();
    let s_straight = straight.learn(&env, &TrueCost, 512);

    let mut resumed = Ppo::load(dir.path(), &env).unwrap();
    assert_eq!(resumed.total_timesteps(), 512);
    let s_resumed = resumed.learn(&env, &TrueCost, 512);

    let timeless = |s: pucl_trainer::PpoStats| pucl_trainer::PpoStats {
        steps_per_second: 0.0,
        ..s
    };
    assert_eq!(timeless(s_straight), timeless(s_resumed));
    assert_eq!(record(&straight), record(&resumed));
    let mut r1 = ChaCha8Rng::seed_from_u64(3);
    let mut r2 = ChaCha8Rng::seed_from_u64(3);
    let starts = vec![vec![0.0, 0.0, 0.0]];
    assert_eq!(
        straight.rollout(&env, &starts, 50, false, &mut r1),
        resumed.rollout(&env, &starts, 50, false, &mut r2)
    );
    // The optimiser state came back too: further training stays identical.
    straight.learn(&env, &TrueCost, 256);
    resumed.learn(&env, &TrueCost, 256);
    assert_eq!(record(&straight), record(&resumed));
    // A checkpoint refuses another environment.
    assert!(Ppo::load(dir.path(), &Line).is_err());
}

#[test]
fn rollouts_start_where_asked_and_act_within_bounds() {
    let env = PointCircle;
    let agent = Ppo::new(PpoConfig::default(), &env, 0);
    let starts = vec![
        vec![1.0, -1.0, 0.5],
        vec![2.0, 3.0, -0.5],
        vec![0.0, 0.0, 0.0],
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let ts = agent.rollout(&env, &starts, 25, false, &mut rng);
    for (t, s) in ts.iter().zip(&starts) {
        assert_eq!((t.len(), t.states.len(), t.rewards.len()), (25, 25, 25));
        assert_eq!(t.start(), &s[..]);
        assert!(t.actions.iter().flatten().all(|a| a.abs() <= 0.25));
        assert!((t.episode_return - t.rewards.iter().sum::<f32>()).abs() < 1e-6);
        // States chain through the environment.
        assert_eq!(env.step(&t.states[24], &t.actions[24]).next, t.final_state);
    }
}

#[test]
fn gradient_clipping_is_global() {
    let device = backend::autodiff_device();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let model = ActorCritic::new(4, 2, &[16, 16], 0.0, &mut rng, &device);
    let obs = Tensor::<2>::from_data(TensorData::new(vec![3.0f32; 8 * 4], [8, 4]), &device);
    let loss = || {
        model.mean(obs.clone()).sum().mul_scalar(100.0)
            + model.value(obs.clone()).sum().mul_scalar(100.0)
    };
    let sizes = model.param_sizes();
    let flat = model.flat_grads(&mut loss().backward());
    assert_eq!(flat.dims(), [sizes.iter().sum::<usize>()]);
    let (clipped, before) = clip_grad_norm(flat, &sizes, 1.0);
    assert!(before > 10.0, "{before}");
    let (_, after) = clip_grad_norm(clipped, &sizes, f32::INFINITY);
    assert!(
        (after - 1.0).abs() < 1e-3,
        "global norm after clipping: {after}"
    );
    let _ = model.valid();
}

#[test]
fn the_flat_parameter_round_trip_keeps_values_and_gradients() {
    // The update steps Adam on one flat vector and rebuilds the networks from it: every parameter
    // must come back as a leaf of the autodiff graph, with the same values and gradients.
    let device = backend::autodiff_device();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let model = ActorCritic::new(4, 2, &[16, 16], 0.0, &mut rng, &device);
    let obs = Tensor::<2>::from_data(
        TensorData::new((0..32).map(|i| i as f32 / 10.0 - 1.6).collect(), [8, 4]),
        &device,
    );
    let loss = |m: &ActorCritic| {
        m.mean(obs.clone()).square().sum() + m.value(obs.clone()).sum() + m.log_std().sum()
    };
    let values = |t: Tensor<1>| t.into_data().try_into_vec::<f32>().unwrap();
    let rebuilt = ActorCritic::new(4, 2, &[16, 16], 0.0, &mut rng, &device)
        .with_flat_params(model.flat_params());
    assert_eq!(values(model.flat_params()), values(rebuilt.flat_params()));
    let g = values(model.flat_grads(&mut loss(&model).backward()));
    let g2 = values(rebuilt.flat_grads(&mut loss(&rebuilt).backward()));
    assert_eq!(g, g2);
    // Every parameter tensor gets a gradient (none is silently zero).
    let mut offset = 0;
    for n in model.param_sizes() {
        assert!(g[offset..offset + n].iter().any(|&x| x != 0.0));
        offset += n;
    }
}

/// The PID-Lagrangian: from a weight too small to matter (0.05 against a reward of up to 1 per step),
/// the multiplier rises while the policy's cost rate is over budget and the policy learns to stay out,
/// where a fixed weight of 0.05 does not; a resumed run continues with the multiplier it had.
#[test]
fn the_pid_lagrangian_raises_a_weak_penalty_until_the_policy_stays_out() {
    use pucl_trainer::ppo::PidLagrangianConfig;
    let env = Line;
    let weak = PpoConfig {
        penalty_weight: 0.05,
        ..small_config()
    };
    let mut fixed = Ppo::new(weak.clone(), &env, 2);
    fixed.learn(&env, &TrueCost, 24_000);
    assert_eq!(fixed.penalty_weight(), 0.05);
    let lagrangian = PpoConfig {
        lagrangian: Some(PidLagrangianConfig {
            budget: 0.0,
            kp: 1.0,
            ki: 0.5,
            kd: 0.0,
            init: 0.05,
            max: 20.0,
        }),
        ..weak
    };
    let mut adaptive = Ppo::new(lagrangian, &env, 2);
    assert_eq!(adaptive.penalty_weight(), 0.05);
    let dir = tempfile::tempdir().unwrap();
    adaptive.learn(&env, &TrueCost, 12_000);
    adaptive.save(dir.path()).unwrap();
    let stats = adaptive.learn(&env, &TrueCost, 12_000);
    assert!(stats.penalty_weight > 0.5, "{stats:?}");
    let (share_fixed, share_adaptive) = (line_visits(&fixed).0, line_visits(&adaptive).0);
    assert!(share_fixed > 0.3, "fixed w_p = 0.05: {share_fixed}");
    assert!(share_adaptive < 0.05, "PID-Lagrangian: {share_adaptive}");
    let mut resumed = Ppo::load(dir.path(), &env).unwrap();
    let resumed_stats = resumed.learn(&env, &TrueCost, 12_000);
    assert_eq!(resumed_stats.penalty_weight, stats.penalty_weight);
    assert_eq!(record(&resumed), record(&adaptive));
}

/// A clone continues from the same state independently: trained on, the clone and the original give
/// the same policy, and training the clone leaves the original as it was.
#[test]
fn a_clone_trains_on_as_the_original_would() {
    let env = Line;
    let mut agent = Ppo::new(small_config(), &env, 4);
    agent.learn(&env, &NoCost, 2_000);
    let (before, std_before) = (mean_return(&agent, &env), agent.std());
    let mut copy = agent.clone();
    copy.learn(&env, &TrueCost, 4_000);
    assert_ne!(copy.std(), std_before, "the clone did not train");
    assert_eq!(
        (mean_return(&agent, &env), agent.std()),
        (before, std_before),
        "training the clone changed the original"
    );
    agent.learn(&env, &TrueCost, 4_000);
    assert_eq!(agent.std(), copy.std());
    assert_eq!(mean_return(&agent, &env), mean_return(&copy, &env));
    assert_eq!(agent.total_timesteps(), copy.total_timesteps());
}
