"""Diagnostic (issue 30): did training see the states where the deterministic policy parks?

``park_probe.py`` found the critic's Q flat in the action at the park points (the last states of
the fresh episodes in which the deterministic policy never picks A up): stepping in and standing
still are valued alike, while at the approach states of successful episodes stepping in is worth
3-4% more. One explanation is coverage: the sampled behaviour rarely stays in park states, so
their Q is extrapolated. This counts, for each park point and each approach state (the same
states as ``park_probe.py``), the run's replay buffer rows (every training transition, the
episode's own goal ignored) that look like it: the cursor holding nothing, at the same offset
from some box j as from A (within ``NEAR``), and at about the same offset from another box k as
from B (within ``NEAR_B``). Of the neighbours near A alone it also counts how many stepped in (the
action's velocity at full speed within 30 degrees of box j's centre, grab on) and how many grabbed
box j in that transition.

If the parks have far fewer neighbours than the approach states, the coverage explanation holds;
if as many, the critic sees these states and still cannot tell the actions apart. Usage (records
go to ``experiments/results/coverage_probe/``)::

    python experiments/coverage_probe.py RUN_DIR [RUN_DIR ...] [--episodes 200]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from coil.sweep import FRESH_EPISODES, FRESH_SEED
from coil.trainer import load_agent, make_env
from failures import classify
from park_probe import PARKED, approach_state

OUT = Path(__file__).resolve().parent / "results" / "coverage_probe"
NEAR, NEAR_B = 0.05, 0.5  # world units: the offset from A, and from B, a neighbour shares


def buffer_rows(run_dir: Path) -> dict[str, np.ndarray]:
    """The training transitions in which the cursor holds nothing: cursor, boxes, action, and which box it held next."""
    stored = torch.load(run_dir / "buffer.pt", weights_only=False)
    size, arrays = stored["size"], stored["arrays"]
    free = arrays["agent"][:size, 2].numpy() < 0.5
    return {
        "cursor": arrays["agent"][:size, :2].numpy()[free],
        "boxes": arrays["objects"][:size, :, :2].numpy()[free],
        "action": arrays["action"][:size].numpy()[free],
        "held_next": arrays["next_objects"][:size, :, 5].numpy()[free] > 0.5,
    }


def neighbours(rows: dict[str, np.ndarray], obs: dict) -> dict:
    """The buffer rows that look like ``obs`` around its goal pair (see the module's docstring)."""
    a, b = (int(g) for g in obs["goal"])
    cursor = obs["agent"][:2]
    to_a, to_b = cursor - obs["objects"][a, :2], cursor - obs["objects"][b, :2]
    offsets = rows["cursor"][:, None, :] - rows["boxes"]  # (rows, boxes, 2): cursor minus each box
    near_a = np.linalg.norm(offsets - to_a, axis=-1) < NEAR  # (rows, j)
    near_b = np.linalg.norm(offsets - to_b, axis=-1) < NEAR_B  # (rows, k)
    boxes = offsets.shape[1]
    pair = near_a[:, :, None] & near_b[:, None, :] & ~np.eye(boxes, dtype=bool)  # (rows, j, k), j != k
    hits = np.argwhere(near_a)  # (row, j)
    velocity, grab = rows["action"][hits[:, 0], :2], rows["action"][hits[:, 0], 2]
    toward = -offsets[hits[:, 0], hits[:, 1]]
    cos = (velocity * toward).sum(-1) / np.maximum(np.linalg.norm(velocity, axis=-1) * np.linalg.norm(toward, axis=-1), 1e-9)
    stepped_in = (cos > np.cos(np.radians(30))) & (np.linalg.norm(velocity, axis=-1) > 0.9) & (grab > 0)
    return {
        "near_a": int(near_a.any(axis=1).sum()),
        "near_a_and_b": int(pair.any(axis=(1, 2)).sum()),
        "stepped_in": int(stepped_in.sum()),
        "grabbed": int(rows["held_next"][hits[:, 0], hits[:, 1]].sum()),
    }


def probe(run_dir: Path, episodes: int) -> dict:
    torch.set_num_threads(1)
    agent, config, step = load_agent(run_dir)
    env = make_env(config.train)
    rows = buffer_rows(run_dir)
    parks, approaches = [], []
    for k in range(episodes):
        seed = FRESH_SEED + k
        episode = classify(agent, env, seed)
        if episode["kind"] == PARKED:
            parks.append({"seed": seed, "to_a": episode["to_a"], **neighbours(rows, env.unwrapped._observation())})
        elif episode["kind"] == "success" and (obs := approach_state(agent, env, seed)) is not None:
            approaches.append({"seed": seed, **neighbours(rows, obs)})
    within = [r for r in parks if r["to_a"] <= 0.9]  # the parks beside A (the others end far from it)
    return {"run": str(run_dir), "step": step, "buffer_rows_free": len(rows["cursor"]), "near": NEAR, "near_b": NEAR_B,
            "parks": summary(parks), "parks_within_0.9": summary(within), "approaches": summary(approaches), "park_rows": parks, "approach_rows": approaches}  # fmt: skip


def summary(rows: list[dict]) -> dict:
    """Medians of each count over the states, and how many states."""
    keys = ("near_a", "near_a_and_b", "stepped_in", "grabbed")
    return {"states": len(rows), **{key: float(np.median([r[key] for r in rows])) if rows else None for key in keys}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--episodes", type=int, default=FRESH_EPISODES)
    args = parser.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    print(f"| run | states: parks (within 0.9 of A), approaches | buffer neighbours, median: near A (within {NEAR}) / of those near B (within {NEAR_B}) / near A and stepped in / near A and grabbed: parks within 0.9 | approaches |")
    print("|---|---|---|---|")
    for run in args.runs:
        result = probe(run, args.episodes)
        (OUT / f"{run.parent.name}-{run.name}.json").write_text(json.dumps(result, indent=1) + "\n")
        p, w, a = result["parks"], result["parks_within_0.9"], result["approaches"]
        cells = lambda s: f"{s['near_a']} / {s['near_a_and_b']} / {s['stepped_in']} / {s['grabbed']}" if s["states"] else "-"  # noqa: E731
        print(f"| {run.name} | {p['states']} ({w['states']}), {a['states']} | {cells(w)} | {cells(a)} |", flush=True)


if __name__ == "__main__":
    main()
