"""Reference: Stable-Baselines3 SAC (MLP 256x2, gamma 0.95) on Stacking Box with the sparse reward,
over a goal-ordered flat observation with egocentric x, y (the inputs of ``--net-encoder ordered``).
Every 5,000 steps the deterministic policy is evaluated as ``coil train`` evaluates (50 episodes,
``coil.trainer.evaluate``), appended to OUT.csv. Measured 2026-12-14 on 2 objects: seed 0 0.66
at 45k, seed 1 0.02 at 50k. Usage::

    python benchmarks/sb3_sparse_reference.py NUM_OBJECTS STEPS OUT.csv [SEED]
"""

from __future__ import annotations

import sys
import time

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback

import coil.envs  # noqa: F401  (registers the environments)
from coil.trainer import evaluate

EVAL_EVERY, EVAL_EPISODES = 5_000, 50


class GoalOrdered(gym.ObservationWrapper):
    """Rows of A, B, then the other objects by index, each with its x, y relative to the agent,
    then the agent: one flat vector."""

    def __init__(self, env):
        super().__init__(env)
        n, d = env.observation_space["objects"].shape
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (n * (d + 2) + env.observation_space["agent"].shape[0],), np.float32)

    def observation(self, obs):
        a, b = (int(g) for g in obs["goal"])
        rows = obs["objects"][[a, b] + [i for i in range(len(obs["objects"])) if i not in (a, b)]]
        egocentric = rows[:, :2] - obs["agent"][None, :2]
        return np.concatenate([np.concatenate([rows, egocentric], 1).ravel(), obs["agent"]]).astype(np.float32)


class Policy:
    """An SB3 model as the agent ``coil.trainer.evaluate`` expects."""

    def __init__(self, model):
        self.model = model

    def act(self, obs, deterministic: bool = False) -> np.ndarray:
        return self.model.predict(obs, deterministic=deterministic)[0]


class Evaluate(BaseCallback):
    def __init__(self, env, out: str):
        super().__init__()
        self.eval_env, self.out, self.start = env, out, time.time()

    def _on_step(self) -> bool:
        if self.num_timesteps % EVAL_EVERY == 0:
            success = evaluate(Policy(self.model), self.eval_env, EVAL_EPISODES)["success_rate"]
            with open(self.out, "a") as f:
                f.write(f"{self.num_timesteps},{success},{time.time() - self.start:.0f}\n")
        return True


def main(num_objects: int, steps: int, out: str, seed: int = 0) -> None:
    torch.set_num_threads(1)
    make = lambda: GoalOrdered(gym.make("coil/StackingBox-v0", num_objects=num_objects))  # noqa: E731
    with open(out, "w") as f:
        f.write("step,success,wall\n")
    model = SAC("MlpPolicy", make(), gamma=0.95, learning_starts=1000, batch_size=256, seed=seed, verbose=0, device="cpu")
    model.learn(steps, callback=Evaluate(make(), out))


if __name__ == "__main__":
    main(int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], int(sys.argv[4]) if len(sys.argv) > 4 else 0)
