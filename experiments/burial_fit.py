"""Diagnostic (issue 30): do a Stacking Box run's critics fit the transitions that first bury A?

``actor_probe.py --burials`` found the critics ranking the grab that drops a box on the goal's A
above the same step with the grab off, although they value the buried state low, and
``failures.py --replay`` counted a thousand or more burials in every COIL run's replay. Most of
those are the grab-and-release cycles of an episode whose A is already buried; what the policy
gets wrong is the first one, from a clear A. This reads a run's saved replay (``buffer.pt``, written
with ``save_buffer``) and its final networks and reward model, and reports:

- how many transitions bury A (another box lands on the goal's A) and how many of them are the
  first in their episode (A clear at every earlier step of the episode);
- the critics' fit there: the twin mean of Q(s, a) against SAC's soft target
  r + gamma (V(s') - alpha log pi) (``coil.sac.soft_target``, the reward the run trains on), the
  mean of each and the median of (Q - target) / |target|, on the first burials with their own
  goal, the same rows with their hindsight goal (A the box that landed, B the goal's A) and 4,096
  rows drawn at random;
- the median of (Q(s, a with the grab off) - Q(s, a)) / |Q(s, a)| on the same rows: what the
  critics think turning the grab off would change.

Records go to ``experiments/results/burial_fit/CAMPAIGN-RUN.json`` (the run directory's parent, then its name). Usage::

    python experiments/burial_fit.py RUN_DIR [RUN_DIR ...]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from failures import goal_a_under_a_box

from coil.sac import soft_target, twin_mean
from coil.trainer import BUFFER, _load_buffer, load_run

OUT = Path(__file__).resolve().parent / "results" / "burial_fit"
RANDOM_ROWS, CHUNK = 4096, 512


def first_burials(buffer) -> tuple[np.ndarray, np.ndarray]:
    """The rows that bury the goal's A, and those of them that are the first in their episode."""
    n = buffer.size
    rows = np.arange(n)
    before, after = goal_a_under_a_box(buffer.objects[:n], buffer.next_objects[:n], buffer.goal[:n])
    burials = np.flatnonzero(~before & after)
    starts = np.ones(n, dtype=bool)
    starts[1:] = ~buffer._follows(rows[:-1], rows[1:])  # row i begins an episode unless it follows row i - 1
    episode = np.cumsum(starts)
    touched = before | after  # A under a box before or after the step
    first_touch = np.full(episode[-1] + 1, n)
    np.minimum.at(first_touch, episode[touched], rows[touched])
    return burials, burials[first_touch[episode[burials]] == burials]


@torch.no_grad()
def fit(run, rows: np.ndarray, goal: np.ndarray) -> dict:
    """The critics' fit on ``rows`` with ``goal``: see the module docstring."""
    agent, q, target, q_off = run.agent, [], [], []
    for k in range(0, len(rows), CHUNK):
        batch = run.buffer._batch(rows[k : k + CHUNK], goal[k : k + CHUNK])
        reward = run.reward(batch)
        batch = batch._replace(action=agent.to_unit_action(batch.action))
        target.append(soft_target(agent, batch, reward))
        q.append(twin_mean(*agent.critic(batch.obs, batch.action)))
        off = batch.action.clone()
        off[:, -1] = -1.0  # Stacking Box's grab, the last column, off
        q_off.append(twin_mean(*agent.critic(batch.obs, off)))
    q, target, q_off = torch.cat(q), torch.cat(target), torch.cat(q_off)
    return {
        "rows": len(rows),
        "q": round(q.mean().item(), 3),
        "target": round(target.mean().item(), 3),
        "relative_error": round(((q - target) / target.abs()).median().item(), 3),
        "grab_off_relative": round(((q_off - q) / q.abs()).median().item(), 4),
    }


def measure(run_dir: Path) -> dict:
    saved = _load_buffer(run_dir / BUFFER)
    if saved is None:
        raise SystemExit(f"no readable {BUFFER} in {run_dir}: this reads runs trained with save_buffer")
    run = load_run(run_dir)
    run.load_buffer_state(saved)
    burials, first = first_burials(run.buffer)
    own = run.buffer.goal[first].astype(np.int64)
    landed = run.buffer.hindsight(first)  # (A, B): the box held at this step and where it landed
    hindsight = np.where((landed >= 0).all(1, keepdims=True), landed, own)
    random = np.random.default_rng(0).integers(0, run.buffer.size, RANDOM_ROWS)
    return {
        "run": run_dir.name,
        "transitions": run.buffer.size,
        "burials": len(burials),
        "first_burials": len(first),
        "first_burials_own_goal": fit(run, first, own),
        "first_burials_hindsight_goal": fit(run, first, hindsight),
        "random_rows": fit(run, random, run.buffer.goal[random].astype(np.int64)),
    }


HEADER = (
    "| run | burials in replay | first in their episode | first burials: Q / target (median relative error) | the same, hindsight goal | random rows | "
    "the grab off, relative to Q: first burials / random |\n|---|---:|---:|---|---|---|---|"
)


def row(r: dict) -> str:
    own, hind, rand = r["first_burials_own_goal"], r["first_burials_hindsight_goal"], r["random_rows"]
    cell = lambda f: f"{f['q']:.1f} / {f['target']:.1f} ({f['relative_error']:+.3f})"  # noqa: E731
    return f"| {r['run']} | {r['burials']} | {r['first_burials']} | {cell(own)} | {cell(hind)} | {cell(rand)} | {own['grab_off_relative']:+.4f} / {rand['grab_off_relative']:+.4f} |"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+", metavar="run", help="run directories with a saved buffer.pt")
    args = parser.parse_args()
    torch.set_num_threads(1)
    OUT.mkdir(parents=True, exist_ok=True)
    print(HEADER)
    for run_dir in args.runs:
        result = measure(run_dir)
        (OUT / f"{run_dir.parent.name}-{run_dir.name}.json").write_text(json.dumps(result, indent=1) + "\n")
        print(row(result), flush=True)


if __name__ == "__main__":
    main()
