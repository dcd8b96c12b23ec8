"""External check of coil's SAC: Pendulum-v1 with MLP networks, 20,000 environment steps per seed.

Published SAC implementations reach a mean return of about -150 to -200 on Pendulum-v1; the
target here is at least -250 within 20,000 steps on each of 3 seeds. Each seed runs in its own
process with one torch thread (two at a time on this 2-core machine); every 1,000 steps the
deterministic policy is evaluated on 10 episodes. Results go to ``benchmarks/results/``
(``sac_pendulum.csv``, ``sac_pendulum.json`` and, with matplotlib, ``sac_pendulum.png``). A seed
whose CSV is complete is not run again. Usage::

    python benchmarks/sac_pendulum.py [--seeds 0 1 2] [--steps 20000] [--jobs 2]
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from coil.buffer import ReplayBuffer
from coil.config import BufferConfig, NetConfig, SACConfig
from coil.sac import SAC

RESULTS = Path(__file__).parent / "results"
TARGET = -250.0
EVAL_EVERY, EVAL_EPISODES = 1000, 10
SAC_CONFIG = SACConfig(gamma=0.99, init_alpha=1.0, warmup_steps=1000, batch_size=256)
NET_CONFIG = NetConfig(hidden=256, mlp_layers=2)


def evaluate(agent: SAC, env: gym.Env, episodes: int) -> float:
    returns = []
    for k in range(episodes):
        obs, _ = env.reset(seed=10_000 + k)
        done, total = False, 0.0
        while not done:
            obs, r, term, trunc, _ = env.step(agent.act(obs, deterministic=True))
            total += r
            done = term or trunc
        returns.append(total)
    return float(np.mean(returns))


def run_seed(seed: int, steps: int) -> list[dict]:
    torch.set_num_threads(1)
    env, eval_env = gym.make("Pendulum-v1"), gym.make("Pendulum-v1")
    agent = SAC(env.observation_space, env.action_space, SAC_CONFIG, NET_CONFIG, seed=seed)
    buffer = ReplayBuffer.for_spaces(env.observation_space, env.action_space, BufferConfig(capacity=steps))
    rng = np.random.default_rng(seed)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    rows, start = [], time.perf_counter()
    for t in range(1, steps + 1):
        action = env.action_space.sample() if t <= SAC_CONFIG.warmup_steps else agent.act(obs)
        next_obs, reward, term, trunc, _ = env.step(action)
        buffer.add(obs, action, reward, next_obs, term)
        obs = env.reset()[0] if term or trunc else next_obs
        if t > SAC_CONFIG.warmup_steps:
            agent.update(buffer.sample(SAC_CONFIG.batch_size, rng))
        if t % EVAL_EVERY == 0:
            rows.append(
                {
                    "seed": seed,
                    "step": t,
                    "mean_return": round(evaluate(agent, eval_env, EVAL_EPISODES), 2),
                    "wall_s": round(time.perf_counter() - start, 1),
                }
            )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--jobs", type=int, default=2, help="processes at once (at most the cores)")
    args = parser.parse_args()
    RESULTS.mkdir(parents=True, exist_ok=True)
    per_seed = RESULTS / "sac_pendulum_runs"
    per_seed.mkdir(exist_ok=True)

    def path(seed):
        return per_seed / f"seed{seed}.csv"

    todo = [s for s in args.seeds if not (path(s).exists() and len(path(s).read_text().splitlines()) == 1 + args.steps // EVAL_EVERY)]
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for seed, rows in zip(todo, pool.map(run_seed, todo, [args.steps] * len(todo))):
            with path(seed).open("w", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=list(rows[0]))
                writer.writeheader()
                writer.writerows(rows)

    rows = [r for s in args.seeds for r in csv.DictReader(path(s).open())]
    with (RESULTS / "sac_pendulum.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    summary = {}
    for s in args.seeds:
        curve = [(int(r["step"]), float(r["mean_return"])) for r in rows if int(r["seed"]) == s]
        reached = next((step for step, ret in curve if ret >= TARGET), None)
        summary[str(s)] = {
            "final_mean_return": curve[-1][1],
            "best_mean_return": max(ret for _, ret in curve),
            "first_step_at_target": reached,
            "wall_s": float([r for r in rows if int(r["seed"]) == s][-1]["wall_s"]),
        }
    result = {
        "command": "python benchmarks/sac_pendulum.py " + f"--seeds {' '.join(map(str, args.seeds))} --steps {args.steps}",
        "target": f"mean return >= {TARGET} within {args.steps} steps on every seed",
        "met": all(v["first_step_at_target"] is not None for v in summary.values()),
        "sac_config": SAC_CONFIG.__dict__,
        "net_config": NET_CONFIG.__dict__,
        "seeds": summary,
    }
    (RESULTS / "sac_pendulum.json").write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result["seeds"], indent=2), "\ntarget met:", result["met"])
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for s in args.seeds:
        curve = [(int(r["step"]), float(r["mean_return"])) for r in rows if int(r["seed"]) == s]
        ax.plot(*zip(*curve), label=f"seed {s}")
    ax.axhline(TARGET, color="k", ls="--", lw=1, label=f"target {TARGET:.0f}")
    ax.set_xlabel("environment steps")
    ax.set_ylabel(f"mean return ({EVAL_EPISODES} episodes)")
    ax.set_title("coil SAC (MLP) on Pendulum-v1")
    ax.legend()
    fig.tight_layout()
    fig.savefig(RESULTS / "sac_pendulum.png", dpi=120)


if __name__ == "__main__":
    main()
