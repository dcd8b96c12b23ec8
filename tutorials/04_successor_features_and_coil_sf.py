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
# # 4. Successor features and COIL-SF
#
# A one-step forward model only sees effects that show up in one step (tutorial 3). COIL-SF looks
# at the **discounted future** of object A instead, through successor features (eqs. 2-4):
#
# $$ \Psi^\pi_A(s, a) = \mathbb E_\pi\Big[\sum_{t \ge 0} \gamma^t \phi(o^A_t) \,\Big|\, s_0 = s, a_0 = a\Big],
#    \qquad \phi(o^A) = o^A , $$
#
# and rewards the change a counterfactual B makes to it (eq. 5):
#
# $$ r_{\text{COIL-SF}} = \lVert \Psi^\pi_A(s, a) - \Psi^\pi_A(\tilde s, a) \rVert^2 . $$

# %%
import inspect
import os

import gymnasium as gym
import matplotlib.pyplot as plt
import numpy as np
import torch

import coil  # noqa: F401
from coil.config import NetConfig, RewardConfig
from coil.analysis import pilot_play, pilot_policy, spearman
from coil.rewards import make_reward, sf_td_target
from coil.sac import observation_dims

SMOKE = os.environ.get("COIL_SMOKE") == "1"
STEPS = 1500 if SMOKE else 20_000
UPDATES = 100 if SMOKE else 4000
torch.set_num_threads(1)

# %% [markdown]
# ## Successor features where they have a closed form
#
# On a Markov chain with transition matrix $P$ and features $\Phi$ (one row per state), the
# successor features solve $\Psi = \Phi + \gamma P \Psi$, so $\Psi = (I - \gamma P)^{-1} \Phi$.
# TD learning reaches the same fixed point by applying the target of eq. 4 over and over;
# `coil.rewards.sf_td_target` is that target:

# %%
print(inspect.getsource(sf_td_target))

# a chain 0 -> 1 -> 2 -> 3 -> 4 -> 4, where only the last state has a feature
gamma = 0.9
P = np.zeros((5, 5))
for i in range(4):
    P[i, i + 1] = 1.0
P[4, 4] = 1.0
Phi = np.zeros((5, 1))
Phi[4] = 1.0
closed_form = np.linalg.solve(np.eye(5) - gamma * P, Phi)

psi, errors = torch.zeros(5, 1, dtype=torch.float64), []
for _ in range(60):
    psi = sf_td_target(torch.as_tensor(Phi), torch.as_tensor(P) @ psi, torch.zeros(5, dtype=torch.float64), gamma)
    errors.append(float(np.abs(psi.numpy() - closed_form).max()))
print("closed form:", np.round(closed_form.ravel(), 3))
print("TD after 60 sweeps:", np.round(psi.numpy().ravel(), 3))
plt.figure(figsize=(5, 2.5))
plt.semilogy(errors)
plt.xlabel("TD sweep")
plt.ylabel("max error")
plt.show()

# %% [markdown]
# State 0 is four steps from the feature, yet its successor feature already holds
# $\gamma^4 = 0.66$ of it: **the future is visible from the start**. A one-step model looking at
# state 0 sees nothing coming. This is why COIL-SF can reward the beginning of an interaction whose
# effect is delayed.
#
# ## Entity-centric successor features on Stacking Box
#
# COIL learns $\Psi_A$ with the set-attention network, by TD, under the current policy. Here the
# policy is the noisy scripted pilot (the skill a learner should end up with), so $\Psi_A$ describes
# where A goes when someone tries to stack it on B. `coil.analysis.pilot_play` collects its episodes,
# with the exact counterfactual reward (`"oracle"`) and whether A is held (`"held_a"`) per step;
# `pilot_policy(env)` is the pilot as the batched policy of the TD target.

# %% [markdown]
# The discount $\gamma$ of $\Psi_A$ sets how far ahead it looks. We learn it twice: with 0.9 (a
# horizon of about ten steps) and with 0.5, coil's default, under which A's next state weighs as
# much as all later ones together.

# %%
env = gym.make("coil/StackingBox-v1", num_objects=3)
buffer = pilot_play(env, STEPS, seed=0, pilot_fraction=1.0, oracle_samples=4)
rng = np.random.default_rng(0)
_, dims = observation_dims(env.observation_space)
coil_sf, losses = {}, {}
for sf_gamma in (0.9, 0.5):
    config = RewardConfig(normalize=False, lr=1e-3, sf_gamma=sf_gamma)
    coil_sf[sf_gamma] = make_reward("coil-sf", dims, 3, buffer, pilot_policy(env), NetConfig(), config)
    losses[sf_gamma] = [float(coil_sf[sf_gamma].update(buffer.sample(128, rng))["model_loss"]) for _ in range(UPDATES)]
plt.figure(figsize=(5, 2.5))
for sf_gamma, curve in losses.items():
    plt.semilogy(curve, label=f"sf_gamma = {sf_gamma}")
plt.xlabel("gradient step")
plt.ylabel("TD loss of Psi_A")
plt.legend()
plt.show()

# %% [markdown]
# ## What COIL-SF rewards, and why the discount matters
#
# Under the stacking policy, moving B changes A's whole future as soon as A is held: the pilot
# would carry A somewhere else. With a long horizon COIL-SF therefore rewards holding A, before
# anything touches B. With a short one it rewards mostly what B's position changes *soon*: A
# resting on B (a B moved away drops it) and the last steps of the carry. The rewards of the two
# discounts have different scales, so compare each one's ratio of "A held" to "otherwise", and its
# rank correlation with the exact one-step counterfactual reward.
#
# With the full budget (run without `COIL_SMOKE`: 20,000 transitions, 4,000 updates per discount,
# about four minutes) we measured:
#
# | sf_gamma | mean reward, A held | mean reward, otherwise | rank correlation with the one-step exact reward |
# |---|---|---|---|
# | 0.9 | 229 | 106 | 0.18 |
# | 0.5 | 1.84 | 3.19 | 0.60 |
#
# The smoke budget is far too small to show the difference. Holding A is half of the skill, so a
# reward for it looks like a curriculum; in training it was a trap: on Stacking Box with boxes 1.5
# times as large (`benchmarks/stacking_box.py --object-scale 1.5`, seed 0) the policy of
# `sf_gamma` 0.9 held A in 24-47% of the steps from 20,000 steps on and put it on B in at most 20% of
# the evaluation episodes up to 105,000 steps; with 0.5 it scored 0.16-0.28 from 15,000 steps and
# 0.44 at 40,000. The discount is not in the paper; `--reward-sf-gamma` sets it.

# %%
batch = buffer.sample(len(buffer), np.random.default_rng(1))
held_a = batch.extras["held_a"].numpy()
exact = batch.extras["oracle"].numpy()
rewards = {sf_gamma: reward(batch).numpy() for sf_gamma, reward in coil_sf.items()}
for sf_gamma, r in rewards.items():
    print(
        f"sf_gamma {sf_gamma}: mean reward while A is held {r[held_a].mean():.3g}, otherwise {r[~held_a].mean():.3g},",
        f"rank correlation with the one-step exact reward {spearman(r, exact):.2f}",
    )
fig, axes = plt.subplots(1, 2, figsize=(9, 3))
for ax, (sf_gamma, r) in zip(axes, rewards.items()):
    ax.hist([r[~held_a], r[held_a]], bins=40, label=["A not held", "A held"], log=True)
    ax.set_xlabel(f"COIL-SF reward, sf_gamma = {sf_gamma}")
    ax.legend()
plt.tight_layout()
plt.show()
