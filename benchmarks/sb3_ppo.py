#!/usr/bin/env python3
"""Stable-Baselines3 PPO on a Python copy of Point-Circle, for comparing steps/s with pucl-trainer.

Benchmark-only: nothing in the crates depends on Python.

    python3 -m venv /tmp/sb3 && /tmp/sb3/bin/pip install torch stable-baselines3 gymnasium
    /tmp/sb3/bin/python benchmarks/sb3_ppo.py [--iterations 10] [--threads N]

Same workload as `cargo bench -p pucl-trainer --bench ppo`: 8 environment copies x 256 steps per
rollout (2048 steps), 10 epochs of 64-sample minibatches, policy and value networks 16,16 with
LeakyReLU, observation and reward normalisation, reward r - 0.5 * c(s') with the true constraint.
The one difference: SB3's Gaussian mean is linear (pucl's is tanh-squashed), which costs nothing.
"""

import argparse
import math
import time

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

LIMIT = 0.25  # action entries are clipped to +-LIMIT, speed additionally to [0, LIMIT]
SIZE = 40.0  # half-width of the square arena
TARGET_RADIUS = 10.0
X_LOW, X_HIGH = -6.0, 6.0  # infeasible iff x <= X_LOW or x >= X_HIGH
EPISODE_LEN = 250
PENALTY = 0.5


class PointCircle(gym.Env):
    """State [x, y, psi]; observation [x, y, cos psi, sin psi]; action [speed, omega]."""

    def __init__(self):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (4,), np.float32)
        self.action_space = gym.spaces.Box(-LIMIT, LIMIT, (2,), np.float32)
        self.state = np.zeros(3)
        self.t = 0

    def _obs(self):
        x, y, psi = self.state
        return np.array([x, y, math.cos(psi), math.sin(psi)], dtype=np.float32)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        r = self.np_random
        self.state = np.array([r.uniform(-5, 5), r.uniform(-5, 5), r.uniform(-math.pi, math.pi)])
        self.t = 0
        return self._obs(), {}

    def step(self, action):
        speed = min(max(float(action[0]), 0.0), LIMIT)
        omega = min(max(float(action[1]), -LIMIT), LIMIT)
        x, y, psi = self.state
        psi += omega
        if psi > math.pi:
            psi -= 2 * math.pi
        elif psi < -math.pi:
            psi += 2 * math.pi
        dx, dy = math.cos(psi) * speed, math.sin(psi) * speed
        x = min(max(x + dx, -SIZE), SIZE)
        y = min(max(y + dy, -SIZE), SIZE)
        self.state = np.array([x, y, psi])
        rho = math.hypot(x, y)
        reward = (y * dx - x * dy) / rho if rho > 1e-2 else 0.0
        reward /= 1.0 + abs(rho - TARGET_RADIUS)
        cost = 1.0 if (x <= X_LOW or x >= X_HIGH) else 0.0
        self.t += 1
        return self._obs(), reward - PENALTY * cost, False, self.t >= EPISODE_LEN, {}


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--iterations", type=int, default=10, help="measured rollouts of 2048 steps")
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    args = p.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    env = VecNormalize(DummyVecEnv([PointCircle for _ in range(8)]), gamma=0.99)
    model = PPO(
        "MlpPolicy",
        env,
        learning_rate=3e-4,
        n_steps=256,
        batch_size=64,
        n_epochs=10,
        gamma=0.99,
        gae_lambda=0.95,
        clip_range=0.2,
        ent_coef=0.01,
        vf_coef=0.5,
        max_grad_norm=0.5,
        policy_kwargs=dict(net_arch=dict(pi=[16, 16], vf=[16, 16]), activation_fn=torch.nn.LeakyReLU),
        device="cpu",
        seed=0,
        verbose=0,
    )
    model.learn(total_timesteps=2048)  # warm-up
    steps = 2048 * args.iterations
    start = time.perf_counter()
    model.learn(total_timesteps=steps, reset_num_timesteps=False)
    elapsed = time.perf_counter() - start
    print(f"sb3 ppo point-circle 16x16: {steps} steps in {elapsed:.2f} s = {steps / elapsed:.0f} steps/s "
          f"(torch {torch.__version__}, {torch.get_num_threads()} threads)")


if __name__ == "__main__":
    main()
