"""How well each learned reward orders transitions the way the simulator oracle does.

Transitions are collected on Stacking Box (3 objects) by a mixture of the scripted pilot (with
noise) and random play, so that stacking happens; for every transition the oracle's exact
counterfactual reward is computed through get_state/set_state. Each learned reward's model is
fitted on a training set with SAC's (untrained) policy for the successor features; then the
Spearman rank correlation between its reward and the oracle's is measured on held-out
transitions, over all of them and separately on the transitions where A is put on B. Usage::

    python benchmarks/reward_vs_oracle.py [--train 20000] [--test 5000] [--updates 3000] [--sf-gamma G]

Writes ``benchmarks/results/reward_vs_oracle.json`` (``reward_vs_oracle_sfG.json`` for a discount of
the successor features other than the default).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import coil  # noqa: F401
from coil.buffer import ReplayBuffer
from coil.config import NetConfig, RewardConfig, SACConfig
from coil.analysis import pilot_play, spearman
from coil.rewards import make_reward
from coil.sac import SAC

RESULTS = Path(__file__).parent / "results"
LEARNED = ("coil-forward", "forward-curiosity", "coil-sf", "sid", "rnd")


def collect(steps: int, seed: int, k: int) -> ReplayBuffer:
    return pilot_play(gym.make("coil/StackingBox-v1", num_objects=3), steps, seed, pilot_fraction=0.6, oracle_samples=k)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--train", type=int, default=20_000, help="training transitions")
    parser.add_argument("--test", type=int, default=5_000, help="held-out transitions")
    parser.add_argument("--updates", type=int, default=3_000, help="gradient steps of each reward's model")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--sf-gamma", type=float, default=RewardConfig.sf_gamma, help="discount of the successor features (COIL-SF, SID)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    config = RewardConfig(normalize=False, sf_gamma=args.sf_gamma)
    train, test = collect(args.train, args.seed, config.counterfactuals), collect(args.test, args.seed + 1, config.counterfactuals)
    env = gym.make("coil/StackingBox-v1", num_objects=3)
    agent = SAC.for_env(env, SACConfig(), NetConfig(), seed=args.seed)
    held_out = test.all_transitions()
    oracle, stacked = held_out.extras["oracle"].numpy(), held_out.extras["onset"].numpy()
    results = {}
    for method in LEARNED:
        reward = make_reward(method, agent.dims, agent.action_dim, train, agent.policy, NetConfig(), config, seed=args.seed)
        rng = np.random.default_rng(args.seed)
        for _ in range(args.updates):
            reward.update(train.sample(256, rng))
        r = reward(held_out).numpy()
        results[method] = {
            "spearman_all": round(spearman(r, oracle), 3),
            "mean_reward_stacking_over_other": round(float(r[stacked].mean() / max(r[~stacked].mean(), 1e-12)), 2),
        }
        print(method, results[method], flush=True)
    out = {
        "command": f"python benchmarks/reward_vs_oracle.py --train {args.train} --test {args.test} --updates {args.updates} --seed {args.seed} --sf-gamma {args.sf_gamma:g}",
        "held_out_transitions": len(test),
        "stacking_transitions_held_out": int(stacked.sum()),
        "oracle_mean_reward_stacking_over_other": round(float(oracle[stacked].mean() / max(oracle[~stacked].mean(), 1e-12)), 2),
        "rewards": results,
    }
    RESULTS.mkdir(exist_ok=True)
    name = "reward_vs_oracle" + ("" if args.sf_gamma == RewardConfig.sf_gamma else f"_sf{args.sf_gamma:g}")
    (RESULTS / f"{name}.json").write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
