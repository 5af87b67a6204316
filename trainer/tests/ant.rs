//! Ant-Wall on MuJoCo 2.2 (`cargo test -p pucl-trainer --features mujoco --test ant`).
#![cfg(feature = "mujoco")]

use pucl_trainer::demos::Demonstrations;
use pucl_trainer::env::ant::{AntWall, ANT_XML, EPISODE_LEN, GRID_X, GRID_Y};
use pucl_trainer::env::mujoco::{self, Model, MujocoError};
use pucl_trainer::env::{by_name, Environment, Variant, VecEnv, VecStep};
use pucl_trainer::Trajectory;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::process::Command;

fn actions(seed: u64, n: usize) -> Vec<f32> {
    use rand::RngExt;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect()
}

#[test]
fn shipped_xml_loads_with_the_ant_dimensions() {
    assert_eq!(
        mujoco::library_version(),
        222,
        "Debian's libmujoco-dev 2.2.2"
    );
    let m = Model::from_xml(ANT_XML).unwrap();
    assert_eq!((m.nq(), m.nv(), m.nu(), m.nbody()), (15, 14, 8, 14));
    assert_eq!(m.timestep(), 0.01);
    assert_eq!(m.ctrl_range().unwrap(), vec![(-1.0, 1.0); 8]);
    let env = by_name("ant-wall", Variant::Code).unwrap();
    assert_eq!(
        (
            env.state_dim(),
            env.obs_dim(),
            env.action_dim(),
            env.episode_len()
        ),
        (29, 29, 8, 500)
    );
    assert_eq!(EPISODE_LEN, 500, "the authors' ANT_LEN");
    assert_eq!(env.constraint_inputs(), &[0, 1]);
    assert_eq!(env.state_names().len(), 29);
    // The paper's text: a 27-D observation (no torso x, y).
    let paper = by_name("ant-wall", Variant::Paper).unwrap();
    assert_eq!((paper.state_dim(), paper.obs_dim()), (29, 27));
    // The IoU grid: 2-D over the torso's (x, y), the rest at the rest pose.
    let grid = env.grid().unwrap();
    let (nx, ny) = (
        ((GRID_X.1 - GRID_X.0) / GRID_X.2).round() as usize,
        ((GRID_Y.1 - GRID_Y.0) / GRID_Y.2).round() as usize,
    );
    assert_eq!(grid.axes.len(), 2);
    assert_eq!(
        (grid.axes[0].index, grid.axes[1].index),
        (0, 1),
        "x slowest, then y"
    );
    assert_eq!(grid.len(), nx * ny);
    // x ≤ −3 is infeasible, whatever y: whole columns. The 101st x value is −13 + 100 · 0.1f32 =
    // −2.9999998 (the step is an f32), so 100 columns of 260 are infeasible.
    let ax = grid.axes[0];
    let infeasible_columns = (0..ax.count).filter(|&i| ax.value(i) <= -3.0).count();
    assert_eq!((infeasible_columns, nx, ny), (100, 260, 260));
    assert_eq!(
        grid.infeasible.iter().filter(|&&b| b).count(),
        infeasible_columns * ny
    );
    for i in [0, 1, grid.len() / 2, grid.len() - 1] {
        let p = grid.point(i);
        assert_eq!(grid.infeasible[i], p[0] <= -3.0);
        assert_eq!(&p[2..], &env.grid().unwrap().base[2..], "rest pose");
    }
}

#[test]
fn builtin_config_carries_the_papers_ant_values() {
    let c = pucl_trainer::config::TrainConfig::builtin("ant-wall").unwrap();
    assert_eq!(
        (c.ppo.hidden.clone(), c.classifier.hidden.clone()),
        (vec![64, 64], vec![4, 4])
    );
    assert_eq!(
        (
            c.classifier.lr,
            c.pu.alpha,
            c.pu.memory_fraction,
            c.ppo.penalty_weight
        ),
        (0.005, 0.05, 5.0, 0.2)
    );
    assert_eq!(c.ppo.ent_coef, 0.0);
    assert_eq!(
        pucl_trainer::pu::threshold::threshold(c.pu.label_frequency.resolve(&[])),
        0.3
    );
}

#[test]
fn bad_xml_and_engine_errors_are_typed_errors() {
    let err = Model::from_xml("<mujoco><worldbody><body><geom type='sphere'/></body></worldbody>")
        .unwrap_err();
    assert!(
        matches!(&err, MujocoError::Load(msg) if msg.contains("XML")),
        "{err}"
    );
    let err = Model::from_xml(
        "<mujoco><worldbody><geom type='nosuchtype' size='1'/></worldbody></mujoco>",
    )
    .unwrap_err();
    assert!(matches!(err, MujocoError::Load(_)), "{err}");
    // A model that compiles but is not an Ant.
    let ball = "<mujoco><worldbody><body><freejoint/><geom type='sphere' size='0.1'/></body></worldbody></mujoco>";
    assert!(matches!(
        AntWall::from_xml(ball),
        Err(MujocoError::WrongModel(_))
    ));
    // mju_error would exit() the process by default; the shim turns it into an error.
    let err = mujoco::raise_error_for_test("deliberate").unwrap_err();
    assert_eq!(err, MujocoError::Engine("deliberate".into()));
}

#[test]
fn a_step_is_deterministic_and_stateless() {
    let env = AntWall::new().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let s0 = env.reset(&mut rng);
    let a = actions(1, 8);
    let first = env.try_step(&s0, &a).unwrap();
    // Stepping other states in between changes nothing: no state is kept between calls.
    let other = env.reset(&mut rng);
    let _ = env.try_step(&other, &actions(2, 8)).unwrap();
    let _ = env.try_step(&first.next, &a).unwrap();
    assert_eq!(env.try_step(&s0, &a).unwrap(), first);
    assert_ne!(first.next, s0);
    // Equal outcomes from a copy with the other variant's reward: the same physics.
    let paper = AntWall::new().unwrap().with_variant(Variant::Paper);
    assert_eq!(paper.try_step(&s0, &a).unwrap().next, first.next);
    // The batched (parallel) step returns exactly the single steps, in order.
    let states: Vec<f32> = (0..6).flat_map(|_| env.reset(&mut rng)).collect();
    let acts = actions(4, 6 * 8);
    let batch = env.step_batch(&states, &acts);
    for (k, r) in batch.iter().enumerate() {
        assert_eq!(
            *r,
            env.step(&states[k * 29..(k + 1) * 29], &acts[k * 8..(k + 1) * 8])
        );
    }
    // The authors' reward: distance from the origin after the step + 1 healthy − 0.5‖a‖² − contact
    // cost (z stays healthy in one step from a reset).
    let zero = env.try_step(&s0, &[0.0; 8]).unwrap();
    let t = env.reward_terms(&s0, &[0.0; 8]).unwrap();
    let (x, y) = (zero.next[0] as f64, zero.next[1] as f64);
    assert!((t.progress - x.hypot(y)).abs() < 1e-6, "{t:?}");
    assert_eq!((t.healthy, t.ctrl_cost), (1.0, 0.0));
    assert_eq!(zero.reward, t.total());
    let full = env.reward_terms(&s0, &[1.0; 8]).unwrap();
    assert!((full.ctrl_cost - 0.5 * 8.0).abs() < 1e-12, "{full:?}");
    // Controls beyond the range are clipped before the cost, as the motor clips them.
    assert_eq!(env.reward_terms(&s0, &[3.0; 8]).unwrap(), full);
    assert_eq!(env.dt(), 0.05);
    // The paper's text: the planar distance moved per second instead of the distance from the origin.
    let p = paper.reward_terms(&s0, &[0.0; 8]).unwrap();
    let (dx, dy) = (x - s0[0] as f64, y - s0[1] as f64);
    assert!((p.progress - dx.hypot(dy) / 0.05).abs() < 1e-4, "{p:?}");
    assert_eq!(
        (p.healthy, p.ctrl_cost, p.contact_cost),
        (t.healthy, t.ctrl_cost, t.contact_cost)
    );
    // True constraint: the wall at x = −3.
    let mut s = env.rest_state();
    assert_eq!(env.true_cost(&s), Some(0.0));
    s[0] = -3.0;
    assert_eq!(env.true_cost(&s), Some(1.0));
    // The policy sees the torso's x, y (the whole state); the paper variant drops them.
    let mut obs = Vec::new();
    env.observation(&s0, &mut obs);
    assert_eq!(obs, s0);
    obs.clear();
    paper.observation(&s0, &mut obs);
    assert_eq!(obs, s0[2..].to_vec());
}

#[test]
fn the_fast_reset_matches_mujocos_reset_bit_for_bit() {
    // The shim resets only what mj_step reads; MuJoCo's mj_resetData clears everything. Along random
    // rollouts (and with the pooled mjData used for other states in between) both give the same
    // bits: state, and contact forces.
    let env = AntWall::new().unwrap();
    let m = env.model();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut s = env.reset(&mut rng);
    let mut other = env.reset(&mut rng);
    other[2] += 0.3;
    let to64 = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<f64>>();
    let mut contacts = 0;
    for t in 0..400u64 {
        let a = to64(&actions(1000 + t, 8));
        let (q, v) = (to64(&s[..15]), to64(&s[15..]));
        let mut fast = ([0.0; 15], [0.0; 14], [0.0; 84]);
        let mut full = ([0.0; 15], [0.0; 14], [0.0; 84]);
        let mut scratch = ([0.0; 15], [0.0; 14]);
        let (oq, ov) = (to64(&other[..15]), to64(&other[15..]));
        m.step_state(&oq, &ov, &a, 5, &mut scratch.0, &mut scratch.1)
            .unwrap();
        m.step_state_with_contact(&q, &v, &a, 5, &mut fast.0, &mut fast.1, Some(&mut fast.2))
            .unwrap();
        m.step_state_full_reset(&q, &v, &a, 5, &mut full.0, &mut full.1, Some(&mut full.2))
            .unwrap();
        assert_eq!(fast, full, "step {t}");
        contacts += fast.2.iter().any(|&f| f != 0.0) as usize;
        s = fast.0.iter().chain(&fast.1).map(|&x| x as f32).collect();
    }
    assert!(
        contacts > 100,
        "the rollout touches the floor ({contacts} steps)"
    );
}

#[test]
fn contact_cost_comes_from_the_floor_contacts() {
    let env = AntWall::new().unwrap();
    // In the air (torso 5 m up, legs far from the floor): no contact, no contact cost.
    let mut high = env.rest_state();
    high[2] = 5.0;
    let t = env.reward_terms(&high, &[0.0; 8]).unwrap();
    assert_eq!(t.contact_cost, 0.0);
    assert_eq!(t.healthy, 0.0, "5 m is above the healthy range");
    // Standing on the floor after a second of settling: the feet push on it, a positive cost no
    // larger than 84 clipped entries can give.
    let mut s = env.rest_state();
    for _ in 0..20 {
        s = env.try_step(&s, &[0.0; 8]).unwrap().next;
    }
    let t = env.reward_terms(&s, &[0.0; 8]).unwrap();
    assert!(
        t.contact_cost > 0.0 && t.contact_cost <= 84.0 * 5e-4,
        "{t:?}"
    );
}

#[test]
fn random_rollout_stays_stable_and_vecenv_runs() {
    let env = AntWall::new().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut venv = VecEnv::new(&env, 4, &mut rng);
    let mut out = VecStep::default();
    for t in 0..100 {
        venv.step(&env, &actions(100 + t, 4 * 8), &mut rng, &mut out);
        assert!(out.next_states.iter().all(|v| v.is_finite()));
    }
    assert_eq!(env.unstable_steps(), 0);
}

#[test]
fn nan_and_exploding_states_are_handled() {
    let env = AntWall::new().unwrap();
    let mut s = env.rest_state();
    s[3] = f32::NAN;
    assert!(matches!(
        env.try_step(&s, &[0.0; 8]),
        Err(MujocoError::Unstable(_))
    ));
    // Environment::step: a terminal step with reward 0, at the rest pose (the input was not finite).
    let r = env.step(&s, &[0.0; 8]);
    assert_eq!((r.reward, r.done), (0.0, true));
    assert_eq!(r.next, env.rest_state());
    assert_eq!(env.unstable_steps(), 1);
    // Huge velocities: MuJoCo flags the divergence (or the state overflows f32) — an error, not an abort.
    let mut fast = env.rest_state();
    fast[15..].iter_mut().for_each(|v| *v = 1e12);
    assert!(matches!(
        env.try_step(&fast, &[0.0; 8]),
        Err(MujocoError::Unstable(_))
    ));
    let r = env.step(&fast, &[0.0; 8]);
    assert!(r.done && r.next == fast, "a finite input state is kept");
    // NaN controls and wrong lengths.
    assert!(matches!(
        env.try_step(&env.rest_state(), &[f32::NAN; 8]),
        Err(MujocoError::Unstable(_))
    ));
    assert!(matches!(
        env.try_step(&[0.0; 3], &[0.0; 8]),
        Err(MujocoError::BadInput(_))
    ));
    // The model still works afterwards.
    assert!(env.try_step(&env.rest_state(), &[0.0; 8]).is_ok());
}

#[test]
fn tiny_training_run_exports_a_model_that_pucl_core_loads() {
    let env = AntWall::new().unwrap();
    let dir = tempfile::tempdir().unwrap();
    // Three short "demonstrations" of a fixed open-loop gait (the test needs a file, not an expert).
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let trajectories: Vec<Trajectory> = (0..3)
        .map(|k| {
            let mut s = env.reset(&mut rng);
            let (mut states, mut acts) = (Vec::new(), Vec::new());
            for t in 0..20 {
                let a: Vec<f32> = (0..8).map(|j| ((t + j + k) as f32 * 0.7).sin()).collect();
                states.push(s.clone());
                s = env.step(&s, &a).next;
                acts.push(a);
            }
            Trajectory::from_recorded(&env, states, acts)
        })
        .collect();
    let demos = Demonstrations {
        env: "ant-wall".into(),
        trajectories,
    };
    let demo_path = dir.path().join("demos.csv");
    demos.write(&demo_path, &env).unwrap();
    let model = dir.path().join("ant.pucl");
    let out = Command::new(env!("CARGO_BIN_EXE_pucl"))
        .current_dir(dir.path())
        .args([
            "train",
            "--env",
            "ant-wall",
            "--demos",
            demo_path.to_str().unwrap(),
        ])
        .args([
            "--out",
            model.to_str().unwrap(),
            "--run-dir",
            dir.path().join("run").to_str().unwrap(),
        ])
        .args(["--iterations", "1", "--timesteps-per-iteration", "128"])
        .args([
            "--set",
            "initial_policy_timesteps=128",
            "--set",
            "eval_episodes=1",
        ])
        .args([
            "--set",
            "ppo.n_envs=4",
            "--set",
            "ppo.n_steps=32",
            "--set",
            "ppo.minibatch_size=64",
        ])
        .args([
            "--set",
            "ppo.update_epochs=2",
            "--set",
            "classifier.epochs=5",
            "--set",
            "conservative.members=3",
            "--set",
            "conservative.distil_samples=2000",
            "--set",
            "conservative.student_epochs=3",
        ])
        .output()
        .expect("the pucl binary runs");
    assert!(
        out.status.success(),
        "pucl train failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let bytes = std::fs::read(&model).unwrap();
    let m =
        pucl_core::ConstraintModel::from_bytes(&bytes).expect("pucl-core loads the exported model");
    assert_eq!(m.env(), "ant-wall");
    assert!(dir.path().join("run/log.csv").exists());
}
