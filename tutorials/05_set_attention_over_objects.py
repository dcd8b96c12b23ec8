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
# # 5. Set attention over objects
#
# Every network in COIL (actor, critic, forward model, successor features) reads the factored
# state the same way ("Implementation Details", Figure 2): the goal objects **A and B are the
# queries** of a scaled dot-product attention, and **all objects and the agent are keys and
# values**. A and B are projected to keys and values by maps of their own; the other $N - 2$ objects
# and the agent share one map. Two consequences of that sharing, both checked numerically below:
#
# 1. the output does not depend on the order of the other $N - 2$ objects (they form a set);
# 2. the same weights run on any number of objects.

# %%
import inspect
import os

import gymnasium as gym
import matplotlib.pyplot as plt
import numpy as np
import torch

import coil  # noqa: F401
from coil.buffer import Obs
from coil.config import NetConfig
from coil.nets import AttentionBlock, SetEncoder

torch.manual_seed(0)
SHUFFLES = 5 if os.environ.get("COIL_SMOKE") == "1" else 100

# %% [markdown]
# ## The encoder
#
# Objects are embedded one by one, in the order A, B, then the others; A's and B's tokens get a
# learned *role* embedding, so the network knows which is which; then A's and B's tokens attend
# over every token. Attention does not care in which order its keys come, so putting A and B first
# only lets their own key and value maps run on the first two tokens and the shared map on the
# rest. (With one map shared by every object, a box that plays no part moved where the trained
# policy aimed at A: the repository's docs/results.md, "A's and B's own key and value maps".) The
# attention is written out in a few lines:

# %%
print(inspect.getsource(SetEncoder.forward))
print(inspect.getsource(AttentionBlock.forward))

# %% [markdown]
# ## Observations from an environment, as a batch

# %%
def batch_of_observations(num_objects, count, seed=0):
    env = gym.make("coil/StackingBox-v1", num_objects=num_objects)
    rows = [env.reset(seed=seed + k)[0] for k in range(count)]
    return Obs(
        torch.as_tensor(np.stack([o["objects"] for o in rows])),
        torch.as_tensor(np.stack([o["agent"] for o in rows])),
        torch.as_tensor(np.stack([o["goal"] for o in rows])),
    )


obs = batch_of_observations(4, 8)
encoder = SetEncoder(object_dim=6, agent_dim=3, extra_dim=0, config=NetConfig())
with torch.no_grad():
    features = encoder(obs)
print("objects:", tuple(obs.objects.shape), "->", "features:", tuple(features.shape))

# %% [markdown]
# ## 1. Shuffling the other objects changes nothing
#
# Permute the rows of every object except A and B (and keep the goal pointing at the same two
# objects): the features agree to float precision.

# %%
def shuffle_others(obs, seed):
    g = torch.Generator().manual_seed(seed)
    objects, goals = [], []
    for o, (a, b) in zip(obs.objects, obs.goal.tolist()):
        perm = torch.randperm(len(o), generator=g)
        objects.append(o[perm])
        where = torch.argsort(perm)  # new position of each old row
        goals.append([int(where[a]), int(where[b])])
    return Obs(torch.stack(objects), obs.agent, torch.tensor(goals))


with torch.no_grad():
    differences = [float((encoder(shuffle_others(obs, s)) - features).abs().max()) for s in range(SHUFFLES)]
print(f"largest change over {SHUFFLES} shuffles:", max(differences))

# %% [markdown]
# Swapping the roles of A and B, on the other hand, does change the output: "A on B" is not "B on A".

# %%
swapped = Obs(obs.objects, obs.agent, obs.goal.flip(1))
with torch.no_grad():
    print("change when A and B swap roles:", float((encoder(swapped) - features).abs().max()))

# %% [markdown]
# ## 2. The same weights on more objects
#
# Nothing in the weights depends on $N$: the encoder built above for 4 objects runs unchanged on
# 2 to 8. (Tutorial 6 and `coil eval --num-objects` use this to test a skill on more objects.)

# %%
sizes = [2, 3, 4, 6, 8]
norms = []
with torch.no_grad():
    for n in sizes:
        f = encoder(batch_of_observations(n, 32, seed=100))
        norms.append(float(f.norm(dim=1).mean()))
        print(f"N = {n}: features {tuple(f.shape)}")
plt.figure(figsize=(4, 2.5))
plt.plot(sizes, norms, "o-")
plt.xlabel("number of objects N")
plt.ylabel("mean feature norm")
plt.title("one encoder, any N")
plt.show()
