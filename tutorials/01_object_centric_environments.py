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
# # 1. Object-centric environments
#
# COIL (Counterfactual Object Interaction Learning, AAAI-24) learns skills that make **two chosen
# objects interact**, without any task reward. Its environments are *object-centric*: the state is
# a set of objects $\{o_1, \dots, o_N\}$ plus the agent, and a goal $g = (A, B)$ names the two
# objects that should interact.
#
# This notebook tours coil's two environments, **Stacking Box** and **Magnetic Blocks**: their
# factored observations, their goals, the ground-truth interaction signals, and what they look like.
#
# The budget comes from the environment variable `COIL_SMOKE`: with `COIL_SMOKE=1` (as the test
# suite runs it) everything is small and takes seconds.

# %%
import os

import gymnasium as gym
import matplotlib.pyplot as plt
import numpy as np

import coil  # registers coil/StackingBox-v1 and coil/MagneticBlocks-v0
from coil.envs.pilots import pilot_for

SMOKE = os.environ.get("COIL_SMOKE") == "1"
EPISODES = 3 if SMOKE else 30
print("environments:", coil.ENV_IDS)

# %% [markdown]
# ## Stacking Box
#
# A cursor flies over a floor of square boxes. It can grab the topmost box that it overlaps (the
# cursor is a disc of radius 0.1, the circle drawn); a held box moved against another box lands on
# top of that box's stack. Heights are integer *levels*. The
# goal $(A, B)$ asks for "A rests directly on B".

# %%
env = gym.make("coil/StackingBox-v1", num_objects=4, render_mode="rgb_array")
obs, info = env.reset(seed=0)
print("goal (A, B):", obs["goal"])
print("columns of obs['objects']:", coil.envs.stacking_box.OBJECT_COLUMNS)
print(np.round(obs["objects"], 2))
print("agent (x, y, holding):", np.round(obs["agent"], 2))
print("info:", info)

# %% [markdown]
# Each row of `obs["objects"]` is one object, always in the same order: this *factored* state is
# what COIL's networks read, with A and B as the queries of an attention layer (tutorial 5).
# A is drawn red, B blue; the green circle is the cursor.

# %%
plt.figure(figsize=(4, 4))
plt.imshow(env.render())
plt.axis("off")
plt.title(f"Stacking Box, goal A={obs['goal'][0]} on B={obs['goal'][1]}")
plt.show()

# %% [markdown]
# ## The interaction, performed by a scripted pilot
#
# `coil.envs.pilots` holds hand-written policies that perform each environment's goal interaction.
# They are not learned: they show what a skill should do, and they produce interaction data for the
# next tutorials. Here the pilot flies to A, grabs it and carries it against B.

# %%
pilot = pilot_for(env)
obs, info = env.reset(seed=1)
frames, rewards, levels = [env.render()], [], []
for t in range(60):
    obs, reward, terminated, truncated, info = env.step(pilot(obs))
    rewards.append(reward)
    levels.append(obs["objects"][:, 2].copy())
    if t % 10 == 9:
        frames.append(env.render())

fig, axes = plt.subplots(1, len(frames), figsize=(2.2 * len(frames), 2.4))
for k, (ax, frame) in enumerate(zip(axes, frames)):
    ax.imshow(frame)
    ax.set_title(f"step {10 * k}", fontsize=8)
    ax.axis("off")
plt.show()

# %% [markdown]
# The environment's own reward is the paper's **sparse ground truth** (Sparse-GT): 1 while A rests
# directly on B. `info["support"]` says which box each box rests on (-1: the floor).

# %%
a, b = obs["goal"]
fig, ax = plt.subplots(figsize=(6, 2.5))
ax.plot(rewards, label="reward (A rests on B)")
ax.plot(np.array(levels)[:, a], "--", label="level of A")
ax.set_xlabel("step")
ax.legend()
plt.show()
print("support:", info["support"], "held:", info["held"])

# %% [markdown]
# ## How hard is this without a pilot?
#
# Random actions almost never stack A on B: exploration is the whole problem, and the reason COIL
# needs an intrinsic reward that points at interactions.

# %%
random_successes, pilot_successes = 0, 0
for episode in range(EPISODES):
    for use_pilot in (False, True):
        obs, info = env.reset(seed=100 + episode)
        hit = False
        for _ in range(100):
            action = pilot(obs) if use_pilot else env.action_space.sample()
            obs, reward, terminated, truncated, info = env.step(action)
            hit |= info["is_success"]
        if use_pilot:
            pilot_successes += hit
        else:
            random_successes += hit
print(f"episodes in which A ends up on B: random {random_successes}/{EPISODES}, pilot {pilot_successes}/{EPISODES}")

# %% [markdown]
# ## Magnetic Blocks
#
# An embodied round agent pushes, turns and grabs square blocks. Two blocks whose facing edges meet
# **parallel** snap together (a small C++ kernel decides, `coil._magnet`) and stay connected. The
# goal $(A, B)$ asks for "A and B are connected". The agent must turn A to match B's orientation
# before the magnet holds: a much harder exploration problem.

# %%
mb = gym.make("coil/MagneticBlocks-v0", num_objects=4, render_mode="rgb_array")
obs, info = mb.reset(seed=1)
print("columns of obs['objects']:", coil.envs.magnetic_blocks.OBJECT_COLUMNS)
print(np.round(obs["objects"], 2))
print("labels:", info["labels"])

# %% [markdown]
# Besides the reward, `info["labels"]` gives the paper's seven **state labels** relative to the
# goal (section "Analysis of COIL-SF Reward"), which tutorial 7 uses to read a learned reward.
# Here the pilot connects A to B; the raster shows which labels hold at each step.

# %%
mb_pilot = pilot_for(mb)
frames, label_rows = [mb.render()], []
for t in range(150):
    obs, reward, terminated, truncated, info = mb.step(mb_pilot(obs))
    label_rows.append([info["labels"][k] for k in coil.envs.magnetic_blocks.LABELS])
    if t % 25 == 24:
        frames.append(mb.render())
print("A and B connected:", info["is_success"])

fig, axes = plt.subplots(1, len(frames), figsize=(2.2 * len(frames), 2.4))
for ax, frame in zip(np.atleast_1d(axes), frames):
    ax.imshow(frame)
    ax.axis("off")
plt.show()

fig, ax = plt.subplots(figsize=(7, 2.5))
ax.imshow(np.array(label_rows).T, aspect="auto", interpolation="nearest", cmap="Greys")
ax.set_yticks(range(len(coil.envs.magnetic_blocks.LABELS)), coil.envs.magnetic_blocks.LABELS, fontsize=8)
ax.set_xlabel("step")
plt.show()

# %% [markdown]
# ## Snapshots: the door to counterfactuals
#
# Both environments can save and restore their full state. Restoring and stepping with the same
# action repeats the future exactly. Tutorial 2 uses this to ask the simulator "what if B had
# been elsewhere?".

# %%
state = mb.unwrapped.get_state()
action = mb.action_space.sample()
first = mb.step(action)[0]
mb.unwrapped.set_state(state)
again = mb.step(action)[0]
print("same next observation after restoring:", np.allclose(first["objects"], again["objects"], atol=1e-5))
