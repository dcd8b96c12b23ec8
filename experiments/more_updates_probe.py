"""Probe (issue 30): do more gradient steps on the same data stop a finished run's parking?

``park_probe.py`` found the critic's Q flat in the action where the deterministic policy parks
beside A, although stepping in for one or two steps and then following the policy succeeds in
the simulator from most of those points; ``coverage_probe.py`` found the parks as densely covered
by the replay buffer as the approach states of successful episodes. If the critic is merely
underfit there (coil makes half a gradient step per environment step), more updates on the same
replay buffer should sharpen it and end the parks. This loads a finished run (networks, reward
model, optimisers, buffer), goes on updating exactly as training does (the reward's model, then
SAC, on batches sampled with the run's relabelling) but collects nothing new, and evaluates the
deterministic and sampled policies on the campaign report's 200 fresh episodes
(``coil.sweep.FRESH_SEED`` on) every ``--every`` updates. Nothing of the run is overwritten.
Usage (records go to ``experiments/results/more_updates_probe/``)::

    python experiments/more_updates_probe.py RUN_DIR [RUN_DIR ...] [--updates 20000] [--every 10000]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from coil.sweep import FRESH_EPISODES, FRESH_SEED
from coil.trainer import eval_envs, evaluate, load_run

OUT = Path(__file__).resolve().parent / "results" / "more_updates_probe"


def fresh(run, envs) -> dict:
    """The policy's success on the fresh episodes: deterministic and sampled."""
    return {policy: evaluate(run.agent, envs, FRESH_EPISODES, seed=FRESH_SEED, deterministic=policy == "deterministic")["success_rate"] for policy in ("deterministic", "sampled")}


def probe(run_dir: Path, updates: int, every: int) -> dict:
    run = load_run(run_dir)
    torch.set_num_threads(1)
    if not run.restore_buffer():
        raise SystemExit(f"{run_dir} has no replay buffer of its checkpoint's step {run.step}")
    envs = eval_envs(run.config.train, FRESH_EPISODES)
    rows = [{"updates": 0, **fresh(run, envs)}]
    print(f"{run_dir.name}: {rows[-1]}", flush=True)
    for k in range(1, updates + 1):
        if run.reward.optimizer is not None:
            run.reward.update(run.sample(for_model=True))
        info = run.agent.update(run.sample(), run.reward)
        if k % every == 0:
            rows.append({"updates": k, **fresh(run, envs), "alpha": float(info["alpha"]), "entropy": float(info["entropy"])})
            print(f"{run_dir.name}: {rows[-1]}", flush=True)
    return {"run": str(run_dir), "step": run.step, "updates_in_training": run.agent.updates - updates, "episodes": FRESH_EPISODES, "first_seed": FRESH_SEED, "rows": rows}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--updates", type=int, default=20_000)
    parser.add_argument("--every", type=int, default=10_000)
    args = parser.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    for run in args.runs:
        result = probe(run, args.updates, args.every)
        (OUT / f"{run.parent.name}-{run.name}.json").write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
