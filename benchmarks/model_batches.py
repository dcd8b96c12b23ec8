"""Diagnostic: can a fresh forward model learn Stacking Box's stacking step, and from which batches?

Reads a run directory with a saved replay buffer (``--save-buffer true``), trains a fresh forward
model (the run's network settings) for UPDATES steps on the first 80% of the buffer and tests it on
the stackings of the last 20% (any box put on another; B = the box it landed on, or a third box,
where the true counterfactual effect is 0) and on the goal's A there. VARIANT picks the batches:

- ``uniform``: as the trainer draws them (the stored goals);
- ``stackings``: a quarter of each batch from the stored stackings, the stacked box as A (an oracle
  selection: it reads the level column as a label);
- ``change``: a quarter from the 0.5% largest changes of any object's x, y, z, held between s and
  s', that object as A (a selection by observed change, no label: ``buffer.largest_changes``, the
  rule of ``--reward-change-batch``).

Prints factual error, COIL-Forward's reward (observed target) and the prediction difference, raw.
Usage::

    python benchmarks/model_batches.py RUN_DIR UPDATES {uniform,stackings,change}
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import torch

from coil.buffer import largest_changes, other_objects
from coil.nets import ForwardModel, make_encoder
from coil.rewards import counterfactual_outputs, gather_object
from coil.trainer import BUFFER, load_run
from stacking_specificity import stackings  # benchmarks/ is on the path when run as a script

CHANGE_QUANTILE = 0.995
SELECTED = 64  # of a batch of 256


def main(run_dir: Path, updates: int, variant: str) -> None:
    torch.set_num_threads(1)
    run = load_run(run_dir)
    run.load_buffer_state(torch.load(run_dir / BUFFER, weights_only=True))
    buf = run.buffer
    n, n_obj = len(buf), buf.objects.shape[1]
    split = int(0.8 * n)
    objects, next_objects = buf.objects[:n], buf.next_objects[:n]
    stacked = np.argwhere(next_objects[:, :, 2] > objects[:, :, 2] + 0.5)  # (transition, box)
    change = largest_changes(objects[:split], next_objects[:split], buf.change_columns, CHANGE_QUANTILE)  # the trainer's rule
    pools = {"stackings": stacked[stacked[:, 0] < split], "change": change}
    rng = np.random.default_rng(0)

    def batch(idx, a):
        b = buf.goal[idx, 1].astype(np.int64)
        clash = b == a  # B must differ from A: another box then
        b[clash] = other_objects(a[clash], n_obj, rng)
        return buf._batch(idx, np.stack([a, b], 1))

    torch.manual_seed(0)
    dims, net = run.agent.dims, run.config.net
    model = ForwardModel(make_encoder("set", dims, run.agent.action_dim, net), run.agent.action_dim, dims[1], net)
    opt = torch.optim.Adam(model.parameters(), lr=run.config.reward.lr)
    start = time.perf_counter()
    for _ in range(updates):
        idx = rng.integers(0, split, 256)
        a = buf.goal[idx, 0].astype(np.int64)
        if variant != "uniform":
            pick = pools[variant][rng.integers(0, len(pools[variant]), SELECTED)]
            idx[:SELECTED], a[:SELECTED] = pick[:, 0], pick[:, 1]
        b = batch(idx, a)
        loss = ((model(b.obs, b.action) - gather_object(b.next_objects, b.goal[:, 0])) ** 2).sum(-1).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    print(f"{run_dir}: {variant}, {updates} updates in {time.perf_counter() - start:.0f} s; "
          f"{len(pools['stackings'])} training stackings, change pool {len(pools['change'])}")

    def report(name, idx, a, b):
        bt = buf._batch(idx, np.stack([a, b], 1))
        with torch.no_grad():
            target, pred = gather_object(bt.next_objects, bt.goal[:, 0]), model(bt.obs, bt.action)
            cf = counterfactual_outputs(model, buf, bt.obs, bt.action, run.config.reward.counterfactuals, np.random.default_rng(1), bt.next_objects)
        values = (((target - pred) ** 2).sum(-1).mean(), ((target[:, None] - cf) ** 2).sum(-1).mean(), ((pred[:, None] - cf) ** 2).sum(-1).mean())
        print(f"| {name} | {len(idx)} | " + " | ".join(f"{float(v):.3f}" for v in values) + " |")

    t, box, support = stackings(buf)
    held_out = t >= split
    t, box, support = t[held_out], box[held_out], support[held_out]
    third = np.array([next(k for k in range(n_obj) if k not in (j, s)) for j, s in zip(box, support)], dtype=np.int64)
    print("| held-out (last 20%) | n | factual error | COIL-Forward (observed) | prediction difference |")
    print("|---|---|---|---|---|")
    report("stacking, B = the box it landed on", t, box, support)
    report("stacking, B = a third box", t, box, third)
    rest = np.arange(split, n)
    goal = buf.goal[rest].astype(np.int64)
    held, held2 = objects[rest, goal[:, 0], 5] > 0.5, next_objects[rest, goal[:, 0], 5] > 0.5
    for name, m in (("grab A", ~held & held2), ("hold A", held & held2), ("A free", ~held & ~held2)):
        report(name, rest[m], goal[m, 0], goal[m, 1])


if __name__ == "__main__":
    main(Path(sys.argv[1]), int(sys.argv[2]), sys.argv[3])
