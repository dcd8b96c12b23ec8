# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.7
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
from coil.rewards import make_reward, pilot_play, pilot_policy, sf_td_target, spearman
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
# where A goes when someone tries to stack it on B. `coil.rewards.pilot_play` collects its episodes,
# with the exact counterfactual reward (`"oracle"`) and whether A is held (`"held_a"`) per step;
# `pilot_policy(env)` is the pilot as the batched policy of the TD target.

# %%
env = gym.make("coil/StackingBox-v0", num_objects=3)
buffer = pilot_play(env, STEPS, seed=0, pilot_fraction=1.0, oracle_samples=4)
rng = np.random.default_rng(0)
_, dims = observation_dims(env.observation_space)
coil_sf = make_reward("coil-sf", dims, 3, buffer, pilot_policy(env), NetConfig(), RewardConfig(normalize=False, lr=1e-3))
losses = [float(coil_sf.update(buffer.sample(128, rng))["model_loss"]) for _ in range(UPDATES)]
plt.figure(figsize=(5, 2.5))
plt.semilogy(losses)
plt.xlabel("gradient step")
plt.ylabel("TD loss of Psi_A")
plt.show()

# %% [markdown]
# ## What COIL-SF rewards
#
# Under the stacking policy, moving B changes A's whole future as soon as A is held: the pilot
# would carry A somewhere else. So COIL-SF already rewards holding A, the first half of the skill,
# before anything touches B. That is the curriculum that makes the interaction learnable.
#
# With the full budget (run without `COIL_SMOKE`: 20,000 transitions, 4,000 updates, about a
# minute) we measured a mean reward of about 230 while A is held against 48 otherwise; the smoke
# budget is far too small to show the difference. The rank correlation with the *one-step* exact
# reward stays near zero: COIL-SF answers a different, longer-term question.

# %%
batch = buffer.sample(len(buffer), np.random.default_rng(1))
r = coil_sf(batch).numpy()
held_a = batch.extras["held_a"].numpy()
exact = batch.extras["oracle"].numpy()
print("mean COIL-SF reward while A is held:", round(float(r[held_a].mean()), 3))
print("mean COIL-SF reward otherwise:      ", round(float(r[~held_a].mean()), 3))
print("rank correlation with the one-step exact reward:", round(spearman(r, exact), 2))
fig, ax = plt.subplots(figsize=(5, 3))
ax.hist([r[~held_a], r[held_a]], bins=40, label=["A not held", "A held"], log=True)
ax.set_xlabel("COIL-SF reward")
ax.legend()
plt.show()
