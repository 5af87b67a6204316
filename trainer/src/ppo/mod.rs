//! PPO-penalty: PPO (clipped surrogate) on the penalised reward `r' = r − w_p · c(s')`, with `w_p`
//! fixed or adapted by a PID-Lagrangian ([`lagrangian`]).
//!
//! [`Ppo::learn`] reads top to bottom like CleanRL's `ppo_continuous_action`: collect `n_steps` from
//! `n_envs` copies, bootstrap, GAE, then `update_epochs` passes of shuffled minibatches with the
//! clipped surrogate, value loss and entropy bonus, global gradient-norm clipping and Adam.
//!
//! Differences from CleanRL, each deliberate: the cost is a parameter ([`Cost`]); episodes cut off
//! by the time limit are bootstrapped with the value of the state reached (as SB3 does) instead of
//! being treated as terminal; actions are sampled on the CPU from the trainer's own RNG; the loss and
//! its gradient with respect to the networks' outputs are computed on the host (`loss.rs`: burn's
//! backward of the same loss, bit for bit), so the autodiff graph holds the networks only.
//!
//! Determinism: one seed drives the weight initialisation, the environment resets, the action noise
//! and the minibatch shuffling (one ChaCha8 stream). A checkpoint ([`Ppo::save`]) holds everything
//! that evolves (weights, Adam state, normalisers, RNG position, the environments' states), so a
//! resumed run ends bit-identical to an uninterrupted one. This file holds the agent and its loop;
//! [`config`] its hyperparameters, [`checkpoint`] the checkpoint files.

mod checkpoint;
mod config;
mod gae;
pub mod lagrangian;
mod loss;
mod network;
mod normalize;

pub use checkpoint::CheckpointError;
pub use config::{PpoConfig, PpoStats};
pub use gae::gae;
pub use lagrangian::{PidLagrangian, PidLagrangianConfig};
pub use network::{clip_grad_norm, ActorCritic, LEAKY_SLOPE};
pub use normalize::RunningMeanStd;

use crate::backend;
use crate::cost::Cost;
use crate::env::{Environment, VecEnv, VecStep};
use crate::trajectory::Trajectory;
use burn::module::Module;
use burn::optim::{Adam, AdamConfig, AdamState, Optimizer as _};
use burn::tensor::{Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::time::Instant;

use loss::{ppo_loss, surrogate, to_host, LossInput, LN_2PI};

/// A PPO-penalty agent: the networks, the optimiser, and the training state of its environments.
/// A clone continues independently from the same state (the same results as the original would give).
#[derive(Clone)]
pub struct Ppo {
    config: PpoConfig,
    env_name: String,
    obs_dim: usize,
    act_dim: usize,
    model: ActorCritic,
    /// burn's Adam, stepped on all parameters at once as one flat vector (one tensor instead of
    /// one per parameter: the same arithmetic per element in a tenth of the operations).
    adam: Adam,
    adam_state: Option<AdamState<1>>,
    rng: ChaCha8Rng,
    obs_rms: RunningMeanStd,
    ret_rms: RunningMeanStd,
    discounted: Vec<f32>,
    venv: VecEnv,
    total_steps: usize,
    /// The PID-Lagrangian's state (`None` with a fixed penalty weight).
    lagrangian: Option<PidLagrangian>,
}

/// The policy's raw outputs for a batch of states.
struct Forward {
    mean: Vec<f32>,
    value: Vec<f32>,
}

impl Ppo {
    /// A fresh agent for `env`; `seed` drives everything random in it.
    pub fn new(config: PpoConfig, env: &dyn Environment, seed: u64) -> Self {
        assert!(
            config.n_envs > 0 && config.n_steps > 0 && config.minibatch_size > 0,
            "non-empty batches"
        );
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (obs_dim, act_dim) = (env.obs_dim(), env.action_dim());
        let model = ActorCritic::new(
            obs_dim,
            act_dim,
            &config.hidden,
            config.init_log_std,
            &mut rng,
            &backend::autodiff_device(),
        );
        let venv = VecEnv::new(env, config.n_envs, &mut rng);
        Ppo {
            env_name: env.name().to_string(),
            obs_dim,
            act_dim,
            model,
            adam: adam(),
            adam_state: None,
            rng,
            obs_rms: RunningMeanStd::new(obs_dim),
            ret_rms: RunningMeanStd::new(1),
            discounted: vec![0.0; config.n_envs],
            venv,
            total_steps: 0,
            lagrangian: config.lagrangian.as_ref().map(PidLagrangian::new),
            config,
        }
    }

    /// The hyperparameters.
    pub fn config(&self) -> &PpoConfig {
        &self.config
    }

    /// Environment steps taken in training so far.
    pub fn total_timesteps(&self) -> usize {
        self.total_steps
    }

    /// The penalty weight the next rollout uses: `w_p`, or the PID-Lagrangian's multiplier.
    pub fn penalty_weight(&self) -> f32 {
        self.lagrangian
            .as_ref()
            .map_or(self.config.penalty_weight, |l| l.weight)
    }

    /// The networks (for inspection).
    pub fn model(&self) -> &ActorCritic {
        &self.model
    }

    /// Trains for at least `timesteps` environment steps (whole rollouts of `n_envs × n_steps`)
    /// on the reward `r − w_p · cost(s')`. Continues from where the previous call stopped, so it can
    /// be called repeatedly, with a different cost each time.
    pub fn learn(&mut self, env: &dyn Environment, cost: &dyn Cost, timesteps: usize) -> PpoStats {
        assert_eq!(
            env.name(),
            self.env_name,
            "learn in the environment the agent was built for"
        );
        let c = self.config.clone();
        let (n, a_dim, o_dim) = (c.n_envs, self.act_dim, self.obs_dim);
        let batch = n * c.n_steps;
        let iterations = timesteps.div_ceil(batch);
        let (low, high) = (env.action_low(), env.action_high());
        let started = Instant::now();
        let mut stats = PpoStats::default();
        let mut cost_sum = 0.0f64;

        // Rollout storage, laid out [step][env].
        let mut obs_buf = vec![0.0f32; batch * o_dim];
        let mut act_buf = vec![0.0f32; batch * a_dim];
        let mut logp_buf = vec![0.0f32; batch];
        let mut val_buf = vec![0.0f32; batch];
        let mut rew_buf = vec![0.0f32; batch];
        let mut done_buf = vec![false; batch];
        let mut step_out = VecStep::default();
        let mut env_actions = vec![0.0f32; n * a_dim];

        for _ in 0..iterations {
            // ---- 1. Rollout: n_steps from each of the n_envs copies with the current policy.
            let policy = self.model.valid();
            let log_std = policy
                .log_std()
                .into_data()
                .try_into_vec::<f32>()
                .expect("f32");
            let std: Vec<f32> = log_std.iter().map(|l| l.exp()).collect();
            let mut finished = Vec::new();
            let penalty_weight = self.penalty_weight();
            let mut rollout_cost = 0.0f64;
            for step in 0..c.n_steps {
                let rows = step * n..(step + 1) * n;
                let mut obs = observations(env, self.venv.states());
                if c.norm_obs {
                    self.obs_rms.update(&obs);
                    self.obs_rms.normalize(&mut obs, c.obs_clip);
                }
                let f = forward(&policy, &obs, o_dim, a_dim);
                for i in 0..n {
                    let row = step * n + i;
                    let mut logp = 0.0;
                    for j in 0..a_dim {
                        let noise: f32 = StandardNormal.sample(&mut self.rng);
                        let a = f.mean[i * a_dim + j] + std[j] * noise;
                        act_buf[row * a_dim + j] = a;
                        logp += -0.5 * noise * noise - log_std[j] - 0.5 * LN_2PI;
                        env_actions[i * a_dim + j] = to_env_action(a, low[j], high[j]);
                    }
                    logp_buf[row] = logp;
                }
                obs_buf[rows.start * o_dim..rows.end * o_dim].copy_from_slice(&obs);
                val_buf[rows.clone()].copy_from_slice(&f.value);

                self.venv
                    .step(env, &env_actions, &mut self.rng, &mut step_out);
                let costs = cost.cost(env, &step_out.next_states);
                for (i, &cost_i) in costs.iter().enumerate().take(n) {
                    let row = step * n + i;
                    rollout_cost += cost_i as f64;
                    let r = step_out.rewards[i] - penalty_weight * cost_i;
                    let done = step_out.terminated[i] || step_out.truncated[i];
                    rew_buf[row] = if c.norm_reward {
                        self.scale_reward(i, r, done)
                    } else {
                        r
                    };
                    done_buf[row] = done;
                }
                // Episodes cut off by the time limit: bootstrap from the value of the state reached.
                let cut: Vec<usize> = (0..n).filter(|&i| step_out.truncated[i]).collect();
                if !cut.is_empty() {
                    let d = env.state_dim();
                    let states: Vec<f32> = cut
                        .iter()
                        .flat_map(|&i| step_out.next_states[i * d..(i + 1) * d].to_vec())
                        .collect();
                    let mut obs = observations(env, &states);
                    if c.norm_obs {
                        self.obs_rms.normalize(&mut obs, c.obs_clip);
                    }
                    let v = forward(&policy, &obs, o_dim, a_dim).value;
                    for (k, &i) in cut.iter().enumerate() {
                        rew_buf[step * n + i] += c.gamma * v[k];
                    }
                }
                finished.extend(step_out.finished.iter().cloned());
            }
            cost_sum += rollout_cost;
            stats.penalty_weight = penalty_weight;
            if let (Some(l), Some(lc)) = (self.lagrangian.as_mut(), c.lagrangian.as_ref()) {
                l.update(lc, (rollout_cost / batch as f64) as f32);
            }
            self.total_steps += batch;
            stats.timesteps += batch;
            stats.episodes += finished.len();
            if !finished.is_empty() {
                let k = finished.len() as f32;
                stats.mean_return = finished.iter().map(|e| e.episode_return).sum::<f32>() / k;
                stats.mean_true_cost = finished
                    .iter()
                    .map(|e| e.true_cost)
                    .sum::<Option<f32>>()
                    .map(|s| s / k);
            }

            // ---- 2. Bootstrap and GAE, one sequence per environment copy.
            let mut obs = observations(env, self.venv.states());
            if c.norm_obs {
                self.obs_rms.normalize(&mut obs, c.obs_clip);
            }
            let last_values = forward(&policy, &obs, o_dim, a_dim).value;
            let mut adv_buf = vec![0.0f32; batch];
            let mut ret_buf = vec![0.0f32; batch];
            for i in 0..n {
                let column =
                    |buf: &[f32]| -> Vec<f32> { (0..c.n_steps).map(|t| buf[t * n + i]).collect() };
                let dones: Vec<bool> = (0..c.n_steps).map(|t| done_buf[t * n + i]).collect();
                let (adv, ret) = gae(
                    &column(&rew_buf),
                    &column(&val_buf),
                    &dones,
                    last_values[i],
                    c.gamma,
                    c.gae_lambda,
                );
                for t in 0..c.n_steps {
                    adv_buf[t * n + i] = adv[t];
                    ret_buf[t * n + i] = ret[t];
                }
            }

            // ---- 3. Update: epochs of shuffled minibatches.
            let device = backend::autodiff_device();
            let param_sizes = self.model.param_sizes();
            let mut indices: Vec<usize> = (0..batch).collect();
            let mut sums = [0.0f64; 6];
            let mut count = 0usize;
            'epochs: for _ in 0..c.update_epochs {
                shuffle(&mut indices, &mut self.rng);
                let mut epoch_kl = 0.0f64;
                let mut epoch_batches = 0usize;
                for mb in indices.chunks(c.minibatch_size) {
                    let m = mb.len();
                    let gather = |buf: &[f32], w: usize| -> Vec<f32> {
                        mb.iter()
                            .flat_map(|&k| buf[k * w..(k + 1) * w].iter().copied())
                            .collect()
                    };
                    let mut adv = gather(&adv_buf, 1);
                    if c.norm_adv && m > 1 {
                        let mean = adv.iter().sum::<f32>() / m as f32;
                        let var = adv.iter().map(|x| (x - mean) * (x - mean)).sum::<f32>()
                            / (m - 1) as f32;
                        let sd = var.sqrt() + 1e-8;
                        adv.iter_mut().for_each(|x| *x = (*x - mean) / sd);
                    }
                    let t2 = |v: Vec<f32>, w: usize| {
                        Tensor::<2>::from_data(TensorData::new(v, [m, w]), &device)
                    };
                    let obs = t2(gather(&obs_buf, o_dim), o_dim);

                    // The networks' outputs in the autodiff graph; the loss and its gradient with
                    // respect to them on the host (`loss.rs`: burn's backward of the same loss, bit for
                    // bit), then backward through the networks from the surrogate
                    // `Σ mean·g_mean + Σ value·g_value + Σ log_std·g_log_std`.
                    let mean = self.model.mean(obs.clone());
                    let value = self.model.value(obs);
                    let log_std = self.model.log_std();
                    let (mean_h, value_h, log_std_h) =
                        (to_host(&mean), to_host(&value), to_host(&log_std));
                    let (actions, old_logp, returns) = (
                        gather(&act_buf, a_dim),
                        gather(&logp_buf, 1),
                        gather(&ret_buf, 1),
                    );
                    let lg = ppo_loss(&LossInput {
                        mean: &mean_h,
                        value: &value_h,
                        log_std: &log_std_h,
                        actions: &actions,
                        old_logp: &old_logp,
                        adv: &adv,
                        returns: &returns,
                        clip_coef: c.clip_coef,
                        ent_coef: c.ent_coef,
                        vf_coef: c.vf_coef,
                    });
                    let fixed = c.fixed_log_std;
                    let loss = surrogate(mean, value, (!fixed).then_some(log_std), &lg, &device);

                    // Backward, global gradient-norm clipping, Adam step (all parameters as one
                    // flat vector).
                    let mut grads = loss.backward();
                    let flat_grad = self.model.flat_grads(&mut grads);
                    let (flat_grad, grad_norm) =
                        clip_grad_norm(flat_grad, &param_sizes, c.max_grad_norm);
                    let (params, state) = self.adam.step(
                        c.learning_rate as f64,
                        self.model.flat_params(),
                        flat_grad,
                        self.adam_state.take(),
                    );
                    self.adam_state = state;
                    self.model = self.model.clone().with_flat_params(params);

                    // Diagnostics.
                    let scalars = [lg.pg_loss, lg.v_loss, lg.entropy];
                    let lr = lg.log_ratio;
                    let kl = lr.iter().map(|&l| (l.exp() - 1.0 - l) as f64).sum::<f64>() / m as f64;
                    let clipped = lr
                        .iter()
                        .filter(|&&l| (l.exp() - 1.0).abs() > c.clip_coef)
                        .count();
                    sums[0] += scalars[0] as f64;
                    sums[1] += scalars[1] as f64;
                    sums[2] += scalars[2] as f64;
                    sums[3] += kl;
                    sums[4] += clipped as f64 / m as f64;
                    sums[5] += grad_norm as f64;
                    count += 1;
                    epoch_kl += kl;
                    epoch_batches += 1;
                }
                if let Some(target) = c.target_kl {
                    if epoch_kl / epoch_batches.max(1) as f64 > target as f64 {
                        break 'epochs;
                    }
                }
            }
            let k = count.max(1) as f64;
            stats.policy_loss = (sums[0] / k) as f32;
            stats.value_loss = (sums[1] / k) as f32;
            stats.entropy = (sums[2] / k) as f32;
            stats.approx_kl = (sums[3] / k) as f32;
            stats.clip_fraction = (sums[4] / k) as f32;
            stats.grad_norm = (sums[5] / k) as f32;
            stats.iterations += 1;
        }
        if stats.episodes == 0 {
            stats.mean_return = f32::NAN;
        }
        stats.total_timesteps = self.total_steps;
        stats.mean_cost = (cost_sum / stats.timesteps.max(1) as f64) as f32;
        stats.std = self.std();
        stats.steps_per_second = stats.timesteps as f64 / started.elapsed().as_secs_f64().max(1e-9);
        stats
    }

    /// Reward scaling: divide by the running standard deviation of the discounted return.
    fn scale_reward(&mut self, i: usize, r: f32, done: bool) -> f32 {
        self.discounted[i] = self.discounted[i] * self.config.gamma + r;
        self.ret_rms.update(&[self.discounted[i]]);
        if done {
            self.discounted[i] = 0.0;
        }
        let scaled = r as f64 / (self.ret_rms.var[0] + 1e-8).sqrt();
        (scaled as f32).clamp(-self.config.reward_clip, self.config.reward_clip)
    }

    /// The policy's standard deviation per action entry (in its `[-1, 1]` space).
    pub fn std(&self) -> Vec<f32> {
        let l = self
            .model
            .log_std()
            .into_data()
            .try_into_vec::<f32>()
            .expect("f32");
        l.into_iter().map(f32::exp).collect()
    }

    /// The policy's action for each state of a flat batch (`n × state_dim`), in the environment's
    /// action space: the mean if `deterministic`, else a sample drawn from `rng`.
    pub fn act(
        &self,
        env: &dyn Environment,
        states: &[f32],
        deterministic: bool,
        rng: &mut dyn Rng,
    ) -> Vec<f32> {
        let policy = self.model.valid();
        self.act_with(&policy, env, states, deterministic, rng)
    }

    fn act_with(
        &self,
        policy: &ActorCritic,
        env: &dyn Environment,
        states: &[f32],
        deterministic: bool,
        rng: &mut dyn Rng,
    ) -> Vec<f32> {
        let (o_dim, a_dim) = (self.obs_dim, self.act_dim);
        let (low, high) = (env.action_low(), env.action_high());
        let mut obs = observations(env, states);
        if self.config.norm_obs {
            self.obs_rms.normalize(&mut obs, self.config.obs_clip);
        }
        let std = self.std();
        let mut actions = forward(policy, &obs, o_dim, a_dim).mean;
        for (k, a) in actions.iter_mut().enumerate() {
            let j = k % a_dim;
            let noise: f32 = if deterministic {
                0.0
            } else {
                StandardNormal.sample(rng)
            };
            *a = to_env_action(*a + std[j] * noise, low[j], high[j]);
        }
        actions
    }

    /// Runs the current policy for `len` steps from each of `starts` (all in one batch), without
    /// training and without touching the agent's state. Stochastic actions come from `rng`.
    ///
    /// Trajectories stop early if the environment terminates. Rewards are the task rewards.
    pub fn rollout(
        &self,
        env: &dyn Environment,
        starts: &[Vec<f32>],
        len: usize,
        deterministic: bool,
        rng: &mut dyn Rng,
    ) -> Vec<Trajectory> {
        let policy = self.model.valid();
        let a_dim = env.action_dim();
        let mut out: Vec<Trajectory> = starts
            .iter()
            .map(|s| Trajectory {
                states: Vec::with_capacity(len),
                actions: Vec::with_capacity(len),
                rewards: Vec::with_capacity(len),
                episode_return: 0.0,
                final_state: s.clone(),
            })
            .collect();
        let mut live: Vec<usize> = (0..starts.len()).collect();
        for _ in 0..len {
            if live.is_empty() {
                break;
            }
            let states: Vec<f32> = live
                .iter()
                .flat_map(|&i| out[i].final_state.clone())
                .collect();
            let actions = self.act_with(&policy, env, &states, deterministic, rng);
            let mut still = Vec::with_capacity(live.len());
            let results = env.step_batch(&states, &actions);
            for ((k, &i), r) in live.iter().enumerate().zip(results) {
                let a = &actions[k * a_dim..(k + 1) * a_dim];
                let t = &mut out[i];
                t.states.push(std::mem::replace(&mut t.final_state, r.next));
                t.actions.push(a.to_vec());
                t.rewards.push(r.reward);
                t.episode_return += r.reward;
                if !r.done {
                    still.push(i);
                }
            }
            live = still;
        }
        out
    }
}

impl std::fmt::Debug for Ppo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ppo")
            .field("total_timesteps", &self.total_timesteps())
            .finish_non_exhaustive()
    }
}

/// The policy's observations of a flat batch of states.
fn observations(env: &dyn Environment, states: &[f32]) -> Vec<f32> {
    let d = env.state_dim();
    let mut obs = Vec::with_capacity(states.len() / d * env.obs_dim());
    for s in states.chunks_exact(d) {
        env.observation(s, &mut obs);
    }
    obs
}

/// One batched forward pass of both networks on the inference device.
fn forward(policy: &ActorCritic, obs: &[f32], o_dim: usize, a_dim: usize) -> Forward {
    let n = obs.len() / o_dim;
    let device = backend::device();
    let x = Tensor::<2>::from_data(TensorData::new(obs.to_vec(), [n, o_dim]), &device);
    let both = Tensor::cat(vec![policy.mean(x.clone()), policy.value(x)], 1);
    let data = both.into_data().try_into_vec::<f32>().expect("f32");
    let w = a_dim + 1;
    let mut f = Forward {
        mean: Vec::with_capacity(n * a_dim),
        value: Vec::with_capacity(n),
    };
    for row in data.chunks_exact(w) {
        f.mean.extend_from_slice(&row[..a_dim]);
        f.value.push(row[a_dim]);
    }
    f
}

/// Maps a policy action in `[-1, 1]` (clipped) onto `[low, high]`.
fn to_env_action(a: f32, low: f32, high: f32) -> f32 {
    low + (a.clamp(-1.0, 1.0) + 1.0) * 0.5 * (high - low)
}

/// Fisher-Yates from the last element down. Kept instead of `SliceRandom::shuffle`: rand 0.10's
/// shuffles forwards with batched dice rolls, a different permutation, so it would change the model
/// bytes of every seed (`shuffle_is_not_slice_random` below).
fn shuffle(v: &mut [usize], rng: &mut ChaCha8Rng) {
    use rand::RngExt;
    for i in (1..v.len()).rev() {
        let j = rng.random_range(0..=i);
        v.swap(i, j);
    }
}

/// Adam as CleanRL configures it (ε = 1e-5; β 0.9, 0.999).
fn adam() -> Adam {
    AdamConfig::new().with_epsilon(1e-5).build()
}

#[cfg(test)]
mod tests {
    use super::shuffle;
    use rand::seq::SliceRandom;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn shuffle_is_not_slice_random() {
        let mut ours: Vec<usize> = (0..64).collect();
        let mut theirs = ours.clone();
        shuffle(&mut ours, &mut ChaCha8Rng::seed_from_u64(7));
        theirs.shuffle(&mut ChaCha8Rng::seed_from_u64(7));
        assert_ne!(ours, theirs, "SliceRandom would give the same minibatches");
        let mut sorted = ours.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..64).collect::<Vec<_>>(), "a permutation");
    }
}
