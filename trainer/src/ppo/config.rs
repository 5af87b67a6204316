//! PPO's hyperparameters ([`PpoConfig`]) and what one call of [`Ppo::learn`](super::Ppo::learn) reports ([`PpoStats`]).

use serde::{Deserialize, Serialize};

use super::lagrangian::PidLagrangianConfig;

/// PPO hyperparameters. Defaults: the paper's table (16,16 networks, lr 3e-4, entropy 0.01) and
/// CleanRL's PPO defaults elsewhere; each environment's own values are in its TOML files
/// (`trainer/configs/<env>.toml` for training, `trainer/configs/experts/<env>.toml` for its expert).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PpoConfig {
    /// Hidden layer sizes of both the policy and the value network.
    pub hidden: Vec<usize>,
    /// Adam learning rate.
    pub learning_rate: f32,
    /// Discount factor γ.
    pub gamma: f32,
    /// GAE λ.
    pub gae_lambda: f32,
    /// Surrogate clipping range ε.
    pub clip_coef: f32,
    /// Entropy bonus coefficient.
    pub ent_coef: f32,
    /// Value loss coefficient.
    pub vf_coef: f32,
    /// Passes over each rollout.
    pub update_epochs: usize,
    /// Minibatch size (samples).
    pub minibatch_size: usize,
    /// Environment copies stepped together.
    pub n_envs: usize,
    /// Steps per copy per rollout (a rollout is `n_envs × n_steps` samples).
    pub n_steps: usize,
    /// Global gradient-norm limit.
    pub max_grad_norm: f32,
    /// Penalty weight `w_p` in `r' = r − w_p · c(s')` (fixed unless `lagrangian` is set).
    pub penalty_weight: f32,
    /// `[ppo.lagrangian]`: adapt the penalty weight by a PID-Lagrangian on the cost given to PPO
    /// ([`PidLagrangianConfig`]); absent: the fixed `penalty_weight` (the paper's PPO-penalty).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lagrangian: Option<PidLagrangianConfig>,
    /// Normalise advantages per minibatch.
    pub norm_adv: bool,
    /// Normalise observations with running statistics (updated during `learn` only).
    pub norm_obs: bool,
    /// Scale rewards by the running standard deviation of the discounted return.
    pub norm_reward: bool,
    /// Clip normalised observations to `±obs_clip`.
    pub obs_clip: f32,
    /// Clip scaled rewards to `±reward_clip`.
    pub reward_clip: f32,
    /// Initial log standard deviation of the policy (in the policy's `[-1, 1]` action space).
    pub init_log_std: f32,
    /// Keep the log standard deviation at `init_log_std` instead of learning it (a policy that must
    /// act under a fixed action noise; not written when `false`).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub fixed_log_std: bool,
    /// Stop an update's epochs early once the approximate KL exceeds this.
    pub target_kl: Option<f32>,
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            hidden: vec![16, 16],
            learning_rate: 3e-4,
            gamma: 0.99,
            gae_lambda: 0.95,
            clip_coef: 0.2,
            ent_coef: 0.01,
            vf_coef: 0.5,
            update_epochs: 10,
            minibatch_size: 64,
            n_envs: 8,
            n_steps: 256,
            max_grad_norm: 0.5,
            penalty_weight: 0.5,
            lagrangian: None,
            norm_adv: true,
            norm_obs: true,
            norm_reward: true,
            obs_clip: 10.0,
            reward_clip: 10.0,
            init_log_std: 0.0,
            fixed_log_std: false,
            target_kl: None,
        }
    }
}

/// What one call of [`Ppo::learn`] did.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PpoStats {
    /// Environment steps taken in this call.
    pub timesteps: usize,
    /// Environment steps taken since [`Ppo::new`].
    pub total_timesteps: usize,
    /// Rollout + update iterations in this call.
    pub iterations: usize,
    /// Episodes finished in this call.
    pub episodes: usize,
    /// Mean task return (no penalty) of the episodes finished in this call's last iteration that
    /// finished any (`NaN` if none did).
    pub mean_return: f32,
    /// Mean true cost per episode (sum over its states) of those episodes, where known.
    pub mean_true_cost: Option<f32>,
    /// Mean penalty cost `c(s')` per step over this call's rollouts.
    pub mean_cost: f32,
    /// The penalty weight of this call's last rollout (`w_p`, or the PID-Lagrangian's multiplier).
    #[serde(default)]
    pub penalty_weight: f32,
    /// Last iteration's mean policy (surrogate) loss.
    pub policy_loss: f32,
    /// Last iteration's mean value loss.
    pub value_loss: f32,
    /// Last iteration's entropy of the policy.
    pub entropy: f32,
    /// Last iteration's mean approximate KL (`(r − 1) − ln r`).
    pub approx_kl: f32,
    /// Last iteration's fraction of samples whose ratio was clipped.
    pub clip_fraction: f32,
    /// Last iteration's mean gradient norm before clipping.
    pub grad_norm: f32,
    /// The policy's standard deviation per action entry (in its `[-1, 1]` space).
    pub std: Vec<f32>,
    /// Wall-clock environment steps per second of this call (rollout + update).
    pub steps_per_second: f64,
}
