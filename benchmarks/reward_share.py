"""Diagnostic: where a Stacking Box COIL-Forward run's learned reward goes on its own replay data.

Reads a run directory with a saved replay buffer (``--train-save-buffer true``; the campaigns
save theirs; without one, 5,000 steps of the run's own policy stand in), draws 20,000 of its last
30,000 transitions, and prints per kind of event (A
stacked, A falls, grab A, release A, holding A still or moving, A free and moving, A at rest: on B, on another box, on the floor; B at rest on A): the
share of transitions, the mean normalised reward and its share of all reward, and two parts of
it: the forward model's factual error ||o_A' - f(s, a)||^2 and the prediction difference
||f(s, a) - f(s~, a)||^2 (what ``RewardConfig.forward_target='predicted'`` pays). A JSON object
of ``BufferConfig`` fields redraws the counterfactuals another way. Usage::

    python benchmarks/reward_share.py RUN_DIR ['{"min_distance": 0.72, "distance_metric": "chebyshev"}']
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import torch

from coil.rewards import counterfactual_outputs, gather_object, pilot_play, prediction_error
from coil.trainer import BUFFER, load_run
from stacking_specificity import rests_on  # benchmarks/ is on the path when run as a script


def main(run_dir: Path, buffer_overrides: dict) -> None:
    run = load_run(run_dir)
    if (run_dir / BUFFER).exists():
        run.load_buffer_state(torch.load(run_dir / BUFFER, weights_only=True))
    else:  # no saved buffer: 5,000 steps of the run's own (stochastic) policy stand in for its replay data
        run.buffer = run.reward.buffer = pilot_play(
            run.env, 5000, seed=1, pilot_fraction=1.0, noise=0.0, oracle_samples=0, policy=run.agent.act, buffer_config=run.config.buffer
        )
    run.buffer.config = dataclasses.replace(run.buffer.config, **buffer_overrides)
    model = run.reward.model
    n = len(run.buffer)
    idx = np.random.default_rng(0).integers(max(0, n - 30_000), n, min(20_000, n))
    b = run.buffer._batch(idx, run.buffer.goal[idx].astype(np.int64))
    scale = float(run.reward.scale.mean_square.sqrt())
    k = run.config.reward.counterfactuals
    with torch.no_grad():
        r = run.reward.raw(b).numpy() / scale
        pred = run.reward.select(model(b.obs, b.action))  # over the columns the run's reward compares
        factual = prediction_error(run.reward.select(gather_object(b.next_objects, b.goal[:, 0])), pred).numpy() / scale
        pred_cf = run.reward.select(counterfactual_outputs(model, run.buffer, b.obs, b.action, k, np.random.default_rng(1), b.next_objects))
        difference = ((pred.unsqueeze(1) - pred_cf) ** 2).sum(-1).mean(1).numpy() / scale
    o, o2, g = b.objects.numpy(), b.next_objects.numpy(), b.goal.numpy()
    rows = np.arange(len(idx))
    a, a2 = o[rows, g[:, 0]], o2[rows, g[:, 0]]  # columns x, y, z, vx, vy, held
    held, held2 = a[:, 5] > 0.5, a2[:, 5] > 0.5
    up, down = a2[:, 2] > a[:, 2] + 0.5, a2[:, 2] < a[:, 2] - 0.5
    moved = np.linalg.norm(a2[:, :2] - a[:, :2], axis=1)
    level = ~up & ~down
    events = {
        "A stacked (level up)": up,
        "A falls (level down)": down & ~up,
        "grab A": ~held & held2 & ~up,
        "release A": held & ~held2 & ~up,
        "hold A, moved < 0.05": held & held2 & level & (moved < 0.05),
        "hold A, moved >= 0.05": held & held2 & level & (moved >= 0.05),
        "A free, moving": ~held & ~held2 & level & (moved > 0.01),
        "A free, at rest": ~held & ~held2 & level & (moved <= 0.01),
    }
    carrying = held & held2 & level & (moved >= 0.05)
    wall = (run.env.unwrapped.arena_half - run.env.unwrapped.half) - np.abs(a2[:, :2]).max(1)  # A's distance to the nearest wall
    events["  of which A at a wall"] = carrying & (wall < 0.02)
    events["  of which A off the walls"] = carrying & (wall >= 0.02)
    b2 = o2[rows, g[:, 1]]
    on_b = rests_on(a2, b2, run.env.unwrapped.half)
    at_rest = events["A free, at rest"]
    events["  at rest on B"] = at_rest & on_b
    events["  at rest on another box"] = at_rest & ~on_b & (a2[:, 2] > 0.5)
    events["  at rest on the floor"] = at_rest & (a2[:, 2] <= 0.5)
    events["B at rest on A (roles swapped)"] = rests_on(b2, a2, run.env.unwrapped.half) & (b2[:, 5] < 0.5)
    print(f"{run_dir}: step {run.step}, {len(idx)} transitions, normalised by {scale:.4g}")
    print("| event | share of transitions | mean reward | share of reward | factual error | prediction difference |")
    print("|---|---|---|---|---|---|")
    for name, m in events.items():
        if m.any():
            print(f"| {name} | {m.mean():.3f} | {r[m].mean():.3f} | {r[m].sum() / r.sum():.3f} | {factual[m].mean():.3f} | {difference[m].mean():.3f} |")


if __name__ == "__main__":
    main(Path(sys.argv[1]), json.loads(sys.argv[2]) if len(sys.argv) > 2 else {})
