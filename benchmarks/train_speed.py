"""Training speed: environment steps per second of coil's SAC against Stable-Baselines3's SAC.

Both train on StackingBox with 4 objects, batch 256, one gradient step per environment step, after
the same number of random warm-up steps; only the steps after warm-up are timed. coil uses its
set-attention networks (default NetConfig), SB3 its ``MultiInputPolicy`` (default [256, 256]
MLPs over the flattened, one-hot-goal observation). Both run in this one process with the same
torch thread count, interleaved over rounds; the ratio is the median over rounds. Needs the
``bench`` extra (stable-baselines3). Usage::

    python benchmarks/train_speed.py [--steps 1500] [--rounds 2] [--threads 1]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import coil  # noqa: F401  (registers the environments)
from coil.buffer import ReplayBuffer
from coil.config import BufferConfig, NetConfig, SACConfig
from coil.sac import SAC

ENV_ID, NUM_OBJECTS, BATCH, WARMUP = "coil/StackingBox-v0", 4, 256, 500


def coil_rate(steps: int, seed: int) -> float:
    env = gym.make(ENV_ID, num_objects=NUM_OBJECTS)
    agent = SAC(env.observation_space, env.action_space, SACConfig(batch_size=BATCH, warmup_steps=WARMUP), NetConfig(), seed=seed)
    buffer = ReplayBuffer.for_spaces(env.observation_space, env.action_space, BufferConfig(capacity=WARMUP + steps))
    rng = np.random.default_rng(seed)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    for t in range(WARMUP + steps):
        if t == WARMUP:
            start = time.perf_counter()
        action = env.action_space.sample() if t < WARMUP else agent.act(obs)
        next_obs, reward, term, trunc, _ = env.step(action)
        buffer.add(obs, action, reward, next_obs, term)
        obs = env.reset()[0] if term or trunc else next_obs
        if t >= WARMUP:
            agent.update(buffer.sample(BATCH, rng))
    return steps / (time.perf_counter() - start)


def sb3_rate(steps: int, seed: int) -> float:
    from stable_baselines3 import SAC as SB3SAC
    from stable_baselines3.common.callbacks import BaseCallback

    class Clock(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps == WARMUP:
                self.start = time.perf_counter()
            return True

    env = gym.make(ENV_ID, num_objects=NUM_OBJECTS)
    model = SB3SAC(
        "MultiInputPolicy", env, batch_size=BATCH, learning_starts=WARMUP, train_freq=1, gradient_steps=1, seed=seed, device="cpu"
    )
    clock = Clock()
    model.learn(total_timesteps=WARMUP + steps, callback=clock)
    return steps / (time.perf_counter() - clock.start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=1500, help="timed training steps per run")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--threads", type=int, default=1, help="torch threads for both")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "train_speed.json")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    rates = {"coil SAC (set attention)": [], "SB3 SAC (MultiInputPolicy)": []}
    for r in range(args.rounds):
        rates["coil SAC (set attention)"].append(coil_rate(args.steps, r))
        rates["SB3 SAC (MultiInputPolicy)"].append(sb3_rate(args.steps, r))
    ratio = statistics.median(a / b for a, b in zip(*rates.values()))
    result = {
        "command": f"python benchmarks/train_speed.py --steps {args.steps} --rounds {args.rounds} --threads {args.threads}",
        "machine": f"{platform.machine()}, {platform.python_implementation()} {platform.python_version()}, torch {torch.__version__}",
        "env": f"{ENV_ID}, {NUM_OBJECTS} objects, batch {BATCH}, 1 update per env step",
        "steps_per_second": {k: [round(v, 1) for v in vs] for k, vs in rates.items()},
        "coil_over_sb3_median": round(ratio, 2),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    for k, vs in rates.items():
        print(f"{k:<28} {statistics.median(vs):7.1f} env steps/s")
    print(f"coil / SB3: {ratio:.2f}x")


if __name__ == "__main__":
    main()
