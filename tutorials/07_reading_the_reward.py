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
# # 7. Reading the reward (Magnetic Blocks)
#
# A reward for "make A and B interact" should be large where A and B interact and small
# everywhere else, including where A interacts with the *wrong* object. The paper checks this for
# COIL-SF on Magnetic Blocks (section "Analysis of COIL-SF Reward", Table 1) by averaging the reward
# over states that carry each of seven labels:
#
# | label | meaning | paper's mean COIL-SF reward | ratio to highest |
# |---|---|---:|---:|
# | No-Event | none of the others | 0.7 | 0.040 |
# | Grab-A | the agent holds A | 14.2 | 0.803 |
# | Grab-B | the agent holds B | 10.7 | 0.604 |
# | Connect-AB | A and B are connected | 17.3 | 0.977 |
# | Connect-AB-Only | ... and no other pair is | 17.7 | 1.0 |
# | Connect-AX | A is connected to another block X | 0.51 | 0.029 |
# | Connect-BX | B is connected to another block X | 1.8 | 0.101 |
#
# (The paper prints 18 for Connect-BX; its ratio, 0.101, says 1.8.) This notebook repeats the
# analysis with coil: Magnetic Blocks' `info["labels"]`, COIL-SF and COIL-Forward learned under the
# scripted pilot's policy (standing in for a trained agent, as in tutorial 4), and the simulator's
# exact one-step counterfactual reward for comparison.

# %%
import inspect
import os

import gymnasium as gym
import matplotlib.pyplot as plt
import numpy as np
import torch

import coil  # noqa: F401
from coil.analysis import format_table, pilot_play, pilot_policy, reward_by_label
from coil.config import NetConfig, RewardConfig
from coil.rewards import make_reward
from coil.sac import observation_dims

SMOKE = os.environ.get("COIL_SMOKE") == "1"
STEPS = 1500 if SMOKE else 30_000  # transitions collected
UPDATES = 60 if SMOKE else 4_000  # gradient steps of each reward's model
torch.set_num_threads(1)

# %% [markdown]
# ## Data with every kind of state
#
# Magnetic Blocks with three blocks. Most episodes are played by the noisy pilot (grab A, turn it
# parallel to B, carry it flush: tutorial 1), the rest at random, so that the data holds
# connections of A to B and, by accident, of A or B to the third block. `pilot_play` stores the
# labels of the state each transition leads to:

# %%
env = gym.make("coil/MagneticBlocks-v0", num_objects=3)
names = env.unwrapped.LABELS
buffer = pilot_play(env, STEPS, seed=0, pilot_fraction=0.7, noise=0.3, oracle_samples=2)
labels = buffer.extras["labels"][: len(buffer)]
for name, count in zip(names, labels.sum(0)):
    print(f"{name:16s} {count:6d} transitions")

# %% [markdown]
# ## Two learned rewards
#
# COIL-SF learns the successor features $\Psi_A(s, a)$ by TD under a policy: here the pilot's,
# through `pilot_policy` (the pilot as a batched function of observation tensors). COIL-Forward
# learns the one-step forward model. Both use the set-attention network of tutorial 5.

# %%
print(inspect.getsource(pilot_policy))
rng = np.random.default_rng(0)
_, dims = observation_dims(env.observation_space)
config = RewardConfig(normalize=False, lr=1e-3)
rewards = {
    "COIL-SF": make_reward("coil-sf", dims, 4, buffer, pilot_policy(env), NetConfig(), config),
    "COIL-Forward": make_reward("coil-forward", dims, 4, buffer, None, NetConfig(), config),
}
for name, module in rewards.items():
    losses = [float(module.update(buffer.sample(128, rng))["model_loss"]) for _ in range(UPDATES)]
    print(f"{name}: model loss {losses[0]:.3g} -> {np.mean(losses[-20:]):.3g}")

# %% [markdown]
# ## The table
#
# Every stored transition is scored by each reward; `reward_by_label` averages the scores per
# label and divides by the highest average.

# %%
batch = buffer.sample(len(buffer), np.random.default_rng(1))  # every transition, shuffled
batch_labels = batch.extras["labels"].numpy()
scores = {name: module(batch).numpy() for name, module in rewards.items()}
scores["exact (simulator)"] = batch.extras["oracle"].numpy()
tables = {name: reward_by_label(values, batch_labels, names) for name, values in scores.items()}
for name, rows in tables.items():
    print(f"\n{name}\n{format_table(rows)}")

# %%
x = np.arange(len(names))
fig, ax = plt.subplots(figsize=(8, 3.5))
for k, (name, rows) in enumerate(tables.items()):
    ax.bar(x + (k - 1) * 0.27, [r["ratio_to_max"] for r in rows], width=0.27, label=name)
ax.set_xticks(x, names, rotation=20, fontsize=8)
ax.set_ylabel("mean reward / highest")
ax.legend(fontsize=8)
plt.tight_layout()
plt.show()

# %% [markdown]
# ## Reading it
#
# With the full budget (no `COIL_SMOKE`: 30,000 transitions, 4,000 updates, about three minutes
# on a 2-core CPU) the run stored in this notebook (`python tutorials/execute.py`, 2026-12-21, with
# A's and B's own key and value maps in the set encoder)
# measured these ratios to the highest mean (3 blocks; Connect-AB and Connect-AB-Only coincide here
# because a third block connected to A or B while they touch would need a fourth to differ):
#
# | label | exact one-step | COIL-Forward | COIL-SF |
# |---|---:|---:|---:|
# | No-Event | 0.011 | 0.20 | 0.44 |
# | Grab-A | 0.32 | 0.60 | 0.60 |
# | Grab-B | 0 | 0.002 | 0 |
# | Connect-AB | 1.0 | 1.0 | 1.0 |
# | Connect-AX | 0.009 | 0.67 | 0.50 |
# | Connect-BX | 0.010 | 0.47 | 0.67 |
#
# - **Grab-B is 0** by coil's rule, not by learning: a B the agent holds, or grabs at this step,
#   is never moved in the counterfactual (it moves with the agent; moving it would intervene on the
#   agent, and in Stacking Box "had the held B been elsewhere" paid for holding B over A). The
#   paper's plain sampling, `BufferConfig(move_held=True)`, moves it and pays these states.
# - The **exact one-step** reward is the cleanest: B's position changes A's very next state almost
#   only when they connect, or while A is pushed with B attached. Its Grab-A value comes from the
#   Grab-A states in which A is already connected to B (the pilot keeps holding A).
# - **COIL-Forward** learns that one-step quantity and ranks Connect-AB first, with a blurrier
#   picture: its model has to guess, from data, where magnetism would have acted.
# - **COIL-SF** asks whether B changes A's *future* under the policy. Under the pilot, which
#   always heads for B, it does almost everywhere: holding A (0.60) more than half as much as
#   touching B, and even after A has connected to the wrong block, because the pilot then carries
#   the wrong compound to B. At coil's default discount of 0.5 (tutorial 4) the differences it
#   measures are small (mean rewards 0.04-0.08 here) and No-Event scores 0.44. Before the default changed from
#   0.9, this table read No-Event 0.32, Grab-A 0.80, Connect-AX 0.66 and Connect-BX 0.79: sharper
#   here, but on Stacking Box that discount paid holding A so well that training learned to hold
#   it (tutorial 4). The paper's Table 1 comes from a *trained* agent's own policy, for which the
#   wrong connections scored low (0.03 and 0.10); under this stand-in policy they do not. Which
#   states a successor-feature reward favours depends on the policy it is learned under: that is
#   the price, and the point, of rewarding long-term dependence.
#
# With `COIL_SMOKE=1` the models are far too briefly trained for the numbers to mean anything.
