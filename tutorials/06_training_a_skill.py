# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.8
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 6. Training a skill
#
# Tutorials 3 and 4 judged COIL's rewards on data from a scripted pilot. Now the agent has to find
# the interaction by itself. COIL (AAAI-24, "Implementation Details") trains a goal-conditioned
# SAC policy $\pi(a \mid s, g)$ on the intrinsic reward alone:
#
# 1. play with $\pi$, drawing a new goal $g = (A, B)$ every episode, and store the transitions;
# 2. at every step sample a batch, take one gradient step of the reward's own model (the forward
#    model $f$ for COIL-Forward), then compute the reward on the batch,
#    $r = \lVert o_A' - f(\tilde s, a) \rVert^2$ with $o_B$ replaced by $K$ samples from the buffer,
#    divide it by a running scale, and take one SAC step on it.
#
# No reward from the environment is used for learning; the env's success signal ("A rests on B")
# only scores the evaluations. `coil.train(config)` does all of it (the command `coil train` calls
# it); this notebook trains COIL-Forward and a curiosity baseline with the same budget, plots their
# success curves and watches the learned policy.

# %%
import os
import tempfile
from pathlib import Path

import gymnasium as gym
import matplotlib.pyplot as plt
import numpy as np
import torch

import coil
from coil.config import RunConfig, SACConfig, TrainConfig
from coil.trainer import load_agent, read_metrics

SMOKE = os.environ.get("COIL_SMOKE") == "1"
OBJECTS = 2
STEPS = 600 if SMOKE else 40_000  # environment steps per run
EVAL_EVERY = 300 if SMOKE else 5_000
EVAL_EPISODES = 2 if SMOKE else 50
WARMUP = 200 if SMOKE else 1_000
OUT = Path(tempfile.mkdtemp(prefix="coil-tutorial-")) if SMOKE else Path("runs/tutorial06")
torch.set_num_threads(1)

# %% [markdown]
# ## A run's configuration
#
# Every setting lives in one frozen dataclass per part (`TrainConfig`, `SACConfig`, `NetConfig`,
# `BufferConfig`, `RewardConfig`), each field with its help text and allowed range; `coil train`
# generates its command-line options from them. The training part:

# %%
for name, field in TrainConfig.__dataclass_fields__.items():
    print(f"{name:15s} {field.default!s:22s} {field.metadata['help']}")

# %% [markdown]
# ## Train COIL-Forward
#
# Two objects (fewer is not easier here: the run stored below reached 0.68 at 40,000 steps, the
# README's three-object main command 0.34 at 20,000). Learning takes tens of thousands of steps:
# every second step costs one gradient step of the forward model, the counterfactual reward on the
# batch ($K = 4$ versions of B per transition) and one SAC step (half a gradient step per env step,
# coil's default), about 20 ms per env step on one core, so the full budget of 40,000 steps per run
# takes 11-14 minutes on a 2-core CPU. Every `eval_every`
# steps the deterministic policy plays `eval_episodes` episodes with random goals; an episode
# succeeds if A ever rests on B. The results go to `OUT/coil-forward/metrics.csv`, next to the run's
# `config.json` and checkpoint.


# %%
def run(method: str) -> Path:
    config = RunConfig(
        train=TrainConfig(
            method=method, num_objects=OBJECTS, steps=STEPS, eval_every=EVAL_EVERY, eval_episodes=EVAL_EPISODES, out=str(OUT / method)
        ),
        sac=SACConfig(warmup_steps=WARMUP),
    )
    result = coil.train(config, progress=True)
    print(method, "final success rate:", result["success_rate"])
    return Path(result["out"])


coil_run = run("coil-forward")

# %% [markdown]
# ## The learning curve
#
# Two numbers per evaluation: the success rate, and the fraction of steps in which the agent holds
# A. The counterfactual reward is large while A is held (B's position then decides where A will
# land) and largest on the step that puts A on B, so it works as a curriculum: holding A comes
# first, stacking follows.


# %%
def metrics(run_dir: Path) -> dict[str, np.ndarray]:
    rows = read_metrics(run_dir)  # metrics.csv, one dict per evaluation
    return {k: np.array([r[k] for r in rows]) for k in ("step", "success_rate", "holding_a_fraction")}


m = metrics(coil_run)
plt.figure(figsize=(6, 3.5))
plt.plot(m["step"], m["success_rate"], "o-", label="success rate")
plt.plot(m["step"], m["holding_a_fraction"], "s--", label="fraction of steps holding A")
plt.xlabel("environment steps")
plt.ylim(-0.02, 1.02)
plt.legend()
plt.title(f"COIL-Forward, Stacking Box, {OBJECTS} objects")
plt.show()

# %% [markdown]
# ## Watch the skill
#
# `load_agent` rebuilds the policy from the run directory. The deterministic policy plays fresh
# episodes until one succeeds (at most 20); that episode is shown every ten steps. A is red, B
# blue, the agent green (filled while it holds a box).


# %%
def episode(agent, env, seed: int) -> tuple[list, int | None]:
    """Frames every ten steps, and the first step at which A rests on B (None if never)."""
    obs, info = env.reset(seed=seed)
    frames, done, t, first = [env.render()], False, 0, None
    while not done:
        obs, _, terminated, truncated, info = env.step(agent.act(obs, deterministic=True))
        done, t = terminated or truncated, t + 1
        if info["is_success"] and first is None:
            first = t
        if t % 10 == 0:
            frames.append(env.render())
    return frames, first


agent, config, step = load_agent(coil_run)
env = gym.make("coil/StackingBox-v1", num_objects=OBJECTS, render_mode="rgb_array")
for tries in range(1, 3 if SMOKE else 21):
    frames, first = episode(agent, env, seed=100 + tries)
    if first is not None:
        break
print(f"checkpoint of step {step}: episode {tries} tried, A first on B at step {first}")
fig, axes = plt.subplots(1, len(frames), figsize=(1.6 * len(frames), 1.8))
for ax, frame in zip(axes, frames):
    ax.imshow(frame)
    ax.axis("off")
plt.show()

# %% [markdown]
# ## A curiosity baseline with the same budget
#
# Forward-Curiosity uses the same forward model, but rewards its prediction error
# $\lVert o_A' - f(s, a) \rVert^2$: surprise about A, wherever it comes from. Nothing in it points
# at B, so it has no reason to prefer stacking A on B over any other surprising motion of A.

# %%
curiosity_run = run("forward-curiosity")
plt.figure(figsize=(6, 3.5))
for name, path in (("COIL-Forward", coil_run), ("Forward-Curiosity", curiosity_run)):
    m = metrics(path)
    plt.plot(m["step"], m["success_rate"], "o-", label=name)
plt.xlabel("environment steps")
plt.ylabel("evaluation success rate")
plt.ylim(-0.02, 1.02)
plt.legend()
plt.show()

# %% [markdown]
# What the full budget gave in the run stored in this notebook (`python tutorials/execute.py`,
# 2026-12-22, `coil/StackingBox-v1`, SAC whose critics read the action in their attention, a 2-core
# CPU shared with one other job, 13.7 and 11.1 minutes):
# COIL-Forward reached 0.04, 0.12, 0.06, 0.20, 0.36, 0.62, 0.68 and 0.68 at 5,000 ... 40,000 steps,
# holding A in 11-26% of the steps (docs/results.md sorts the failed episodes of such runs: most
# never pick A up). Forward-Curiosity, same budget and seed: 0.22 at its best (35,000 steps),
# 0.04-0.18 otherwise; it grabs A (up to 33% of the steps) but rarely puts it on B. One run of each
# method is an anecdote: evaluations swing by 0.1-0.2 between checkpoints, and
# seeds differ.
# The repository's benchmark (`python benchmarks/stacking_box.py`) runs every method on three
# objects with several seeds; its committed figure, if you have the repository:

# %%
figure = Path("../benchmarks/results/stacking_box.png")
if figure.exists():
    plt.figure(figsize=(8, 5))
    plt.imshow(plt.imread(figure))
    plt.axis("off")
    plt.show()
