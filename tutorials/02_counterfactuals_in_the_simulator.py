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
# # 2. What is an interaction? Counterfactuals in the simulator
#
# COIL's definition (section "Learning Interaction Skills with Counterfactual Forward Model"):
# objects A and B interact in a transition $(s_t, a_t, s_{t+1})$ if there is a counterfactual
# state $\tilde o^B_t$ of B that would have changed A's next state. Replace $o^B_t$ by
# $\tilde o^B_t$, apply the same action, and compare:
#
# $$ r(s_t, a_t, s_{t+1}) = \lVert o^A_{t+1} - \tilde o^A_{t+1} \rVert^2 $$
#
# COIL has to *learn* a model to estimate $\tilde o^A_{t+1}$. A simulator can compute it exactly:
# save the state, move B, step with the same action, look at A. This notebook does that with coil's
# environments, through `get_state`, `intervene` and `set_state`.

# %%
import inspect
import os

import gymnasium as gym
import matplotlib.pyplot as plt
import numpy as np

import coil  # noqa: F401  (registers the environments)
from coil.envs.pilots import pilot_for
from coil.rewards import oracle_reward

SMOKE = os.environ.get("COIL_SMOKE") == "1"
K = 2 if SMOKE else 8  # counterfactual states of B per transition

# %% [markdown]
# ## One intervention, by hand
#
# A scripted pilot carries A towards B. We stop just before A lands on B, save the state, and
# step twice from it: once as it happened, once with B moved to a corner.

# %%
env = gym.make("coil/StackingBox-v1", num_objects=3, render_mode="rgb_array")
layout = {"objects": np.array([[-1.0, 0.0], [1.0, 0.0], [-2.0, -2.0]]), "agent": np.array([-1.0, 0.0])}
obs, info = env.reset(seed=0, options={"goal": (0, 1), "layout": layout})
pilot = pilot_for(env)
u = env.unwrapped
while True:  # until the next step would put A on B
    state = u.get_state()
    action = pilot(obs)
    obs, reward, terminated, truncated, info = env.step(action)
    if info["is_success"]:
        break
factual = obs["objects"][0].copy()
factual_frame = env.render()

b_elsewhere = np.array([2.2, 2.2, 0, 0, 0, 0])  # an observation row: x, y, z, vx, vy, held
u.set_state(u.intervene(state, 1, b_elsewhere))
counterfactual = env.step(action)[0]["objects"][0]
counterfactual_frame = env.render()

fig, axes = plt.subplots(1, 2, figsize=(7, 3.5))
for ax, frame, title in zip(axes, (factual_frame, counterfactual_frame), ("as it happened", "had B been in the corner")):
    ax.imshow(frame)
    ax.set_title(title)
    ax.axis("off")
plt.show()
print("A's next state, factual        (x, y, z):", np.round(factual[:3], 2))
print("A's next state, counterfactual (x, y, z):", np.round(counterfactual[:3], 2))
print("squared difference:", round(float(((factual - counterfactual) ** 2).sum()), 3))

# %% [markdown]
# With B in the corner, A would not have been put on anything: it would still be held at level 0.
# The transition **is** an interaction between A and B.
#
# `intervene` is the only environment-specific part: it edits a snapshot. Here is Stacking Box's:

# %%
print(inspect.getsource(type(u).intervene))

# %% [markdown]
# ## The exact counterfactual reward along an episode
#
# `coil.rewards.oracle_reward` averages the squared difference over several counterfactual states
# of B, stepping a scratch copy of the environment. COIL draws those states from the replay buffer
# ("in-distribution intervention"); here we draw them from the objects seen in this episode.

# %%
print(inspect.getsource(oracle_reward))


# %%
def oracle_along_pilot_episode(env_id, steps, seed):
    env = gym.make(env_id, num_objects=3)
    scratch = gym.make(env_id, num_objects=3)
    pilot = pilot_for(env)
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    seen, oracle, success = [obs["objects"]], [], []
    for _ in range(steps):
        state = env.unwrapped.get_state()
        action = pilot(obs)
        next_obs, reward, terminated, truncated, info = env.step(action)
        pool = np.concatenate(seen)  # object rows seen so far: plausible states for B
        rows = pool[rng.integers(0, len(pool), K)]
        a, b = (int(g) for g in obs["goal"])
        oracle.append(oracle_reward(scratch, state, action, next_obs, a, b, rows))
        success.append(info["is_success"])
        seen.append(next_obs["objects"])
        obs = next_obs
    return np.array(oracle), np.array(success)


oracle, success = oracle_along_pilot_episode("coil/StackingBox-v1", 60, seed=1)
fig, ax = plt.subplots(figsize=(7, 2.8))
ax.plot(oracle, label="exact counterfactual reward (A, B)")
ax.fill_between(range(len(success)), 0, success * oracle.max(), alpha=0.15, label="A rests on B")
ax.set_xlabel("step")
ax.legend()
plt.show()
print("reward while A rests on B:", np.round(oracle[success].mean(), 2) if success.any() else None)
print("reward before:", np.round(oracle[~success].mean(), 3))

# %% [markdown]
# Before A reaches B the reward is small: it is not zero only when a counterfactual B happens to
# land in A's way (A is then stacked on it) or on top of A (and pushes it). From the stacking step
# on it is large, and it stays large while A rests on B: move B away and A would fall. That is the
# ground truth every learned COIL reward tries to estimate.
#
# ## Magnetic Blocks: subtler effects
#
# In Magnetic Blocks A and B are connected by a weld. Moving B away changes A's next state only if
# something is pushing the pair: then A, free of B's weight, would move differently. The effect is
# real but small in one step; COIL-SF looks at the long-term future instead (tutorial 4).

# %%
oracle_mb, success_mb = oracle_along_pilot_episode("coil/MagneticBlocks-v0", 60 if SMOKE else 150, seed=1)
fig, ax = plt.subplots(figsize=(7, 2.8))
ax.plot(oracle_mb, label="exact counterfactual reward (A, B)")
ax.fill_between(range(len(success_mb)), 0, success_mb * max(oracle_mb.max(), 1e-6), alpha=0.15, label="A connected to B")
ax.set_xlabel("step")
ax.legend()
plt.show()
