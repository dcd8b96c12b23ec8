"""Diagnostic: where does a Stacking Box policy park, and does a box that plays no part move it?

Issue 30's failures mostly never pick A up: the deterministic policy stops 0.1-0.4 outside A's
reach (``experiments/failures.py``). This reads that parking point directly. For each of
``--layouts`` fresh layouts (first seed ``coil.sweep.FRESH_SEED``, the campaign report's) the
third box, neither A nor B, is put at ``--moves`` random places at least 1.5 (Chebyshev, centre to
centre) from A and from B, the cursor starts 1.2 beside A holding nothing, and the deterministic
policy moves it for 40 steps with the grab output forced off. Where the cursor settles (its mean
over the last 10 steps) is the policy's *sink*: where it would try to grab A. It prints, per run:

- the share of sinks within the cursor's reach of A (Chebyshev distance from A's centre at most
  the footprint's half side plus the cursor's radius, 0.45 at the default size): where a grab
  would pick A up;
- the median over layouts of the largest distance of a layout's sinks from their mean: how far
  the parking point moves when only the uninvolved third box moves (0 for a policy whose aim at A
  ignores it);
- how the sinks lean toward B: the mean cosine between a sink's offset from A's centre and the
  direction from A to B, over the sinks within reach and over those outside it (0 for a policy
  that aims at A wherever B is; 1 for one whose sinks all lie on A's side that faces B);
- the deterministic policy's success on the 200 fresh episodes, split by how far the nearest
  other box starts from A (centre to centre, Chebyshev);
- then, per run, the aim of the actor and of the critic's best direction near A with the cursor
  holding nothing (``grab_diagnostic.critic_aim``): degrees off the direction to A and the lean
  toward B, per band of distance from A's centre.

Usage (runs of 3 or more objects)::

    python experiments/sinks.py RUN_DIR [RUN_DIR ...] [--layouts 30] [--moves 6]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from coil.envs import stacking_box as sb
from coil.sweep import FRESH_EPISODES, FRESH_SEED
from coil.trainer import load_agent, make_env
from grab_diagnostic import critic_aim

START, SETTLE_STEPS, MEAN_OF, FAR = 1.2, 40, 10, 1.5
NEAREST_BINS = ((0.0, 1.0), (1.0, 1.5), (1.5, 2.5), (2.5, np.inf))


def chebyshev(p: np.ndarray, q: np.ndarray) -> float:
    return float(np.abs(p - q).max())


def sink(agent, env, goal: tuple[int, int], xy: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Where the deterministic policy's cursor settles from ``start`` with the grab forced off."""
    obs, _ = env.reset(seed=0, options={"goal": goal, "layout": {"objects": xy, "agent": start}})
    path = []
    for _ in range(SETTLE_STEPS):
        action = agent.act(obs, deterministic=True)
        action[2] = -1.0  # never grab: the motion alone
        obs, *_ = env.step(action)
        path.append(obs["agent"][:2].copy())
    return np.mean(path[-MEAN_OF:], axis=0)


def sinks(agent, env, layouts: int, moves: int, rng: np.random.Generator) -> tuple[float, float, float, float]:
    """(share of sinks within reach of A, median spread of a layout's sinks, mean cosine of the
    sinks' offsets from A with B's direction from A, within reach and outside it)."""
    u = env.unwrapped
    reach, lim = u.half + sb.AGENT_RADIUS, sb.ARENA_HALF - u.half - sb.LAYOUT_MARGIN
    within, spreads, lean = [], [], []
    for k in range(layouts):
        obs, _ = env.reset(seed=FRESH_SEED + k)
        goal = (int(obs["goal"][0]), int(obs["goal"][1]))
        a, b = goal
        third = next(j for j in range(u.num_objects) if j not in goal)
        xy = obs["objects"][:, :2].astype(np.float64)
        side = 1.0 if xy[a, 0] + START < sb.ARENA_HALF - sb.AGENT_RADIUS else -1.0
        start = xy[a] + (side * START, 0.0)
        points = []
        while len(points) < moves:
            place = rng.uniform(-lim, lim, 2)
            if min(chebyshev(place, xy[a]), chebyshev(place, xy[b]), chebyshev(place, start)) < FAR:
                continue
            moved = xy.copy()
            moved[third] = place
            points.append(sink(agent, env, goal, moved, start) - xy[a])
        points = np.array(points)  # (moves, 2), relative to A's centre
        within += [chebyshev(p, 0.0) <= reach for p in points]
        spreads.append(float(np.abs(points - points.mean(0)).max()))
        to_b = (xy[b] - xy[a]) / np.linalg.norm(xy[b] - xy[a])
        lean += [float(p @ to_b / max(np.linalg.norm(p), 1e-9)) for p in points]
    within, lean = np.array(within), np.array(lean)
    mean = lambda xs: float(xs.mean()) if xs.size else float("nan")  # noqa: E731
    return float(within.mean()), float(np.median(spreads)), mean(lean[within]), mean(lean[~within])


def success_by_nearest(agent, env) -> list[tuple[int, float]]:
    """(episodes, success rate) of the deterministic policy per bin of ``NEAREST_BINS``."""
    nearest, success = [], []
    for k in range(FRESH_EPISODES):
        obs, _ = env.reset(seed=FRESH_SEED + k)
        a = int(obs["goal"][0])
        xy = obs["objects"][:, :2].copy()
        nearest.append(min(chebyshev(xy[j], xy[a]) for j in range(len(xy)) if j != a))
        done, won = False, False
        while not done:
            obs, _, terminated, truncated, info = env.step(agent.act(obs, deterministic=True))
            won |= bool(info["is_success"])
            done = terminated or truncated
        success.append(won)
    nearest, success = np.array(nearest), np.array(success)
    return [(int(sel.sum()), float(success[sel].mean()) if sel.any() else float("nan")) for sel in ((nearest >= lo) & (nearest < hi) for lo, hi in NEAREST_BINS)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--layouts", type=int, default=30)
    parser.add_argument("--moves", type=int, default=6)
    args = parser.parse_args()
    torch.set_num_threads(1)
    bins = " | ".join(f"nearest {lo:g}-{hi:g}" for lo, hi in NEAREST_BINS)
    print(f"| run | step | sinks within reach of A | median spread of a layout's sinks | lean toward B: within reach, outside | success on {FRESH_EPISODES} fresh episodes by the nearest other box's distance from A at the start (episodes: success): {bins} |")
    print("|---|---|---|---|---|" + "---|" * len(NEAREST_BINS))
    aims = {}
    for run in args.runs:
        agent, config, step = load_agent(run)
        env = make_env(config.train)
        if not config.train.env_id.startswith("coil/StackingBox-") or env.unwrapped.num_objects < 3:
            raise SystemExit(f"{run}: this diagnostic reads Stacking Box runs of 3 or more objects")
        share, spread, lean_in, lean_out = sinks(agent, env, args.layouts, args.moves, np.random.default_rng(0))
        by_bin = " | ".join(f"{n}: {rate:.2f}" for n, rate in success_by_nearest(agent, env))
        print(f"| {run.name} | {step} | {share:.2f} | {spread:.2f} | {lean_in:+.2f}, {lean_out:+.2f} | {by_bin} |", flush=True)
        aims[run.name] = critic_aim(agent, env, np.random.default_rng(0))
    bands = next(iter(aims.values())).keys()
    print("\naim near A, holding nothing: degrees off the direction to A, then the lean toward B, of the actor / the critic's best direction, by distance from A's centre")
    print("| run | " + " | ".join(bands) + " |\n|---|" + "---|" * len(bands))
    for name, aim in aims.items():
        cells = (f"{a['actor']:.0f} / {a['critic']:.0f} deg, {a['actor_lean']:+.2f} / {a['critic_lean']:+.2f}" for a in aim.values())
        print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
