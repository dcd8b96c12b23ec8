"""Probe (issue 30): do n-step targets end the oracle's parking beside A?

``park_probe.py`` found, at the oracle's parks (the SAC of the time, ``stacking_box_runs/3obj-oracle-s0``, now ``stacking_box_flat_heads_runs``),
the critic's Q(s, step in) no higher than Q(s, park) (11.35 against 11.40, median) although its
own value after the grab, discounted by the steps to it, is higher (12.64). A one-step target
prices an action by what the *policy* does next, and at a park the policy's next step leads back
to the park, so one step in is worth no more than staying: the critic is self-consistent and
still flat. An uncorrected n-step target (r_t + gamma r_t+1 + ... + gamma^n V(s_t+n) along the
stored trajectory; Sutton 1988, as in Rainbow, D4PG and DrQ-v2 with n = 3) prices it by what the
*behaviour* did for n steps, and the sampled behaviour that stepped in mostly went on to grab.

This trains the campaign's oracle run (its config.json: 3 objects, every default) with n-step
targets patched into ``Run.sample`` (the oracle's reward is stored for every goal with each
transition, so a relabelled goal's n rewards are exact; an episode's end or termination cuts the
sum short), then evaluates the final checkpoint on the campaign report's 200 fresh episodes
(``coil.sweep.FRESH_SEED`` on), deterministic and sampled, and sorts the deterministic policy's
failures as ``failures.py --fresh`` does. Beside it: the campaign run's own 50-episode curve at
the same steps (same 50 evaluation seeds). Runs resume. Records go to
``experiments/results/nstep_probe/n<N>/3obj-oracle-s<SEED>/``::

    python experiments/nstep_probe.py --seeds 0 1 [--n 3] [--steps 60000]   # one process per seed
    python experiments/nstep_probe.py --table [--n 3]
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import json
from pathlib import Path

import numpy as np
import torch

from coil.config import RunConfig
from coil.sweep import FRESH_EPISODES, FRESH_SEED, fresh_success
from coil.trainer import CHECKPOINT, Run, load_agent, make_env, read_metrics_rows, train
from failures import classify

ROOT = Path(__file__).resolve().parent
OUT = ROOT / "results" / "nstep_probe"
CAMPAIGN = ROOT.parent / "benchmarks" / "results" / "stacking_box_flat_heads_runs"  # flat heads, as its records were made
ONE_STEP_SAMPLE = Run.sample  # the trainer's own batches, which the patch keeps for the reward's model


def nstep_batch(buffer, batch_size: int, rng: np.random.Generator, relabel: float, n: int, gamma: float):
    """A SAC batch whose rows are n-step transitions: the oracle's reward summed with discount
    along the stored episode for the row's (relabelled) goal, the next state n steps on (fewer at
    an episode's end). The target's gamma (1 - done) becomes gamma^m (1 - done at the last step)
    by rewriting done, so that ``compute_loss_q`` runs unchanged."""
    idx = buffer._starts(batch_size, rng)
    goal = buffer._goals(idx, rng, relabel)
    table = buffer.extras["oracle"]
    reward = table[idx].copy()
    last, cur = idx.copy(), idx.copy()
    steps, alive = np.ones(len(idx)), np.ones(len(idx), dtype=bool)
    for i in range(1, n):
        nxt = (cur + 1) % buffer.capacity
        alive &= buffer._follows(cur, nxt)
        reward[alive] += gamma**i * table[nxt[alive]]
        last[alive], steps[alive] = nxt[alive], steps[alive] + 1
        cur = nxt
    batch = buffer._batch(idx, goal)
    t = buffer._tensor
    done = 1.0 - gamma ** (steps - 1) * (1.0 - buffer.done[last])
    return batch._replace(
        next_objects=t(buffer.next_objects[last]),
        next_agent=t(buffer.next_agent[last]),
        done=t(done.astype(np.float32)),
        extras={**batch.extras, "oracle": t(reward)},
    )


def patch(n: int) -> None:
    def sample(self, for_model: bool = False):
        if for_model:
            return ONE_STEP_SAMPLE(self, for_model)
        return nstep_batch(self.buffer, self.config.sac.batch_size, self.rng, self.relabel, n, self.config.sac.gamma)

    Run.sample = sample


def curve(run_dir: Path) -> dict[int, float]:
    return {int(float(r["step"])): float(r["success_rate"]) for r in read_metrics_rows(run_dir)}


def probe(seed: int, n: int, steps: int) -> dict:
    source = CAMPAIGN / f"3obj-oracle-s{seed}"
    config = RunConfig.from_dict(json.loads((source / "config.json").read_text()))
    out = OUT / f"n{n}" / source.name
    config = dataclasses.replace(config, train=dataclasses.replace(config.train, steps=steps, out=str(out)))
    patch(n)
    train(config, resume=(out / CHECKPOINT).exists())
    torch.set_num_threads(1)
    fresh = dict(zip(("deterministic", "sampled"), fresh_success(out)))  # as the campaign report's, cached in eval_fresh.json
    agent, _, _ = load_agent(out)
    env = make_env(config.train)
    kinds = collections.Counter(classify(agent, env, FRESH_SEED + e)["kind"] for e in range(FRESH_EPISODES))
    result = {"run": source.name, "n": n, "step": steps, "episodes": FRESH_EPISODES, "first_seed": FRESH_SEED, **fresh,
              "failures": dict(kinds), "curve": curve(out), "campaign_curve": curve(source)}
    (out / "result.json").write_text(json.dumps(result, indent=1) + "\n")
    return result


def table(n: int) -> str:
    lines = ["| run | fresh 200: deterministic / sampled | failures | 50 episodes every 10,000 steps: n-step (campaign's one-step run) |", "|---|---|---|---|"]
    for path in sorted((OUT / f"n{n}").glob("*/result.json")):
        r = json.loads(path.read_text())
        pairs = " ".join(f"{int(s) // 1000}k {v:.2f} ({r['campaign_curve'].get(s, float('nan')):.2f})" for s, v in r["curve"].items() if int(s) % 10_000 == 0)
        fails = ", ".join(f"{k}: {v}" for k, v in sorted(r["failures"].items()) if k != "success")
        lines.append(f"| {r['run']} | {r['deterministic']:.3f} / {r['sampled']:.3f} | {fails} | {pairs} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--n", type=int, default=3)
    parser.add_argument("--steps", type=int, default=60_000)
    parser.add_argument("--table", action="store_true")
    args = parser.parse_args()
    if not args.table:
        for seed in args.seeds:
            print(json.dumps(probe(seed, args.n, args.steps)))
    print(table(args.n))


if __name__ == "__main__":
    main()
