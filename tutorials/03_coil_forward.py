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
# # 3. COIL-Forward: a learned counterfactual
#
# The simulator of tutorial 2 can replay a transition with B moved; an agent cannot. COIL-Forward
# learns a **forward model** $f$ that predicts A's next state from the factored state and the
# action (eq. 1):
#
# $$ \hat o^A_{t+1} = f(o^A_t, o^B_t, a_t, \text{the rest}) $$
#
# and then asks the model instead of the simulator: with $o^B_t$ replaced by a counterfactual
# $\tilde o^B_t$ drawn from the replay buffer,
#
# $$ r_{\text{COIL-Forward}} = \lVert o^A_{t+1} - f(o^A_t, \tilde o^B_t, a_t, \dots) \rVert^2 . $$
#
# This notebook fits $f$ on Stacking Box data and compares its reward with the exact one.

# %%
import inspect
import os

import gymnasium as gym
import matplotlib.pyplot as plt
import numpy as np
import torch

import coil  # noqa: F401
from coil.config import NetConfig, RewardConfig
from coil.analysis import pilot_play, spearman
from coil.rewards import coil_forward_reward, make_reward
from coil.sac import observation_dims

SMOKE = os.environ.get("COIL_SMOKE") == "1"
STEPS = 1500 if SMOKE else 20_000  # transitions collected
UPDATES = 100 if SMOKE else 3000  # gradient steps of the forward model
torch.set_num_threads(1)

# %% [markdown]
# ## Data: play that sometimes stacks
#
# Random actions almost never stack A on B (tutorial 1), so the data mixes the scripted pilot, with
# noise, and random play: `coil.analysis.pilot_play` plays each episode one way or the other. Each
# transition also stores, in `buffer.extras`, the simulator's exact counterfactual reward
# (`"oracle"`, for comparison) and whether A was put on B in that step (`"onset"`).

# %%
env = gym.make("coil/StackingBox-v1", num_objects=3)
buffer = pilot_play(env, STEPS, seed=0, pilot_fraction=0.6, oracle_samples=4)
rng = np.random.default_rng(0)
print(f"{len(buffer)} transitions, {int(buffer.extras['onset'].sum())} of them put A on B")

# %% [markdown]
# ## The reward module
#
# `make_reward("coil-forward", ...)` builds the forward model (the set-attention network of
# tutorial 5, with a head that predicts the change of $o^A$) and the reward. Its reward is a pure
# function of tensors:

# %%
print(inspect.getsource(coil_forward_reward))
_, dims = observation_dims(env.observation_space)
reward = make_reward("coil-forward", dims, 3, buffer, None, NetConfig(), RewardConfig(normalize=False))
losses = []
for _ in range(UPDATES):
    losses.append(float(reward.update(buffer.sample(256, rng))["model_loss"]))
plt.figure(figsize=(5, 2.5))
plt.semilogy(losses)
plt.xlabel("gradient step")
plt.ylabel("forward-model loss")
plt.show()

# %% [markdown]
# ## Learned against exact
#
# On every stored transition: the learned reward, the simulator's exact one, and whether A was
# stacked on B in that step.

# %%
batch = buffer.sample(len(buffer), np.random.default_rng(1))
learned = reward(batch).numpy()
exact = batch.extras["oracle"].numpy()
stacked = batch.extras["onset"].numpy()
fig, ax = plt.subplots(figsize=(5, 4))
ax.scatter(exact[~stacked], learned[~stacked], s=4, alpha=0.3, label="other steps")
ax.scatter(exact[stacked], learned[stacked], s=20, color="red", label="A put on B")
ax.set_xlabel("exact counterfactual reward (simulator)")
ax.set_ylabel("COIL-Forward reward (learned)")
ax.legend()
plt.show()
print("mean learned reward, stacking steps / others:", round(float(learned[stacked].mean() / learned[~stacked].mean()), 1) if stacked.any() else None)
print("rank correlation with the exact reward:", round(spearman(learned, exact), 2))

# %% [markdown]
# The learned reward is highest on the stacking steps, where B's position decides where A ends up.
# But it misses what the simulator sees on every step *after* the stacking: while A rests on B,
# moving B would drop A. The forward model has never seen a box left hanging, so for it A stays
# where it is whatever B does. A one-step model can only see effects that show in one step: the
# motivation for COIL-SF, which looks at the discounted future of A (tutorial 4).
