"""Diagnostic: does a Stacking Box COIL-Forward run's reward know *which* box A was stacked on?

Reads a run directory with a saved replay buffer (``--save-buffer true``). For every stacking in
the buffer (any box put on another: its level goes up), it asks the run's forward model about that
transition twice: with the goal (A = the stacked box, B = the box it landed on), where the true
counterfactual "had B been elsewhere" changes A's next state, and with B = a third box, where it
does not (the simulator's reward is 0). It prints for both the factual error ||o_A' - f(s, a)||^2,
COIL-Forward's reward ||o_A' - f(s~, a)||^2 (``forward_target='observed'``, the paper's eq. 1) and
the prediction difference ||f(s, a) - f(s~, a)||^2 (``'predicted'``), raw (not normalised), with
B~ drawn as the run draws it. Then the factual error by event on the last 3,000 stored transitions
against 3,000 new ones of the run's own policy, which tells how much of the reward is the model's
error on data it has not fitted. Usage::

    python benchmarks/stacking_specificity.py RUN_DIR
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch

from coil.rewards import counterfactual_outputs, gather_object, pilot_play
from coil.trainer import BUFFER, load_run


def rests_on(top: np.ndarray, bottom: np.ndarray, half: float) -> np.ndarray:
    """Per row, whether the box with state ``top`` sits above the box ``bottom`` (a higher level,
    footprints overlapping: centres closer than a box side in x and y); states are (T, 6) rows of
    x, y, z, vx, vy, held and ``half`` the boxes' half side."""
    return (top[:, 2] > bottom[:, 2] + 0.5) & (np.abs(top[:, :2] - bottom[:, :2]).max(1) < 2 * half)


def stackings(buffer) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(transition, stacked box, the box it landed on) of every stacking in the buffer."""
    n = len(buffer)
    objects, next_objects = buffer.objects[:n], buffer.next_objects[:n]
    t, box = np.nonzero(next_objects[:, :, 2] > objects[:, :, 2] + 0.5)
    support = []
    for ti, j in zip(t, box):
        after = next_objects[ti]  # a stacked box sits at its support's x, y, one level higher
        below = [k for k in range(len(after)) if k != j and np.abs(after[k, :2] - after[j, :2]).max() < 1e-3 and abs(after[k, 2] - after[j, 2] + 1) < 0.5]
        support.append(below[0] if below else -1)
    support = np.array(support, dtype=np.int64)
    keep = support >= 0
    return t[keep], box[keep], support[keep]


def rewards(run, idx, a, b) -> tuple[float, float, float]:
    """Mean factual error, COIL-Forward reward and prediction difference for goal (a, b) per row."""
    batch = run.buffer._batch(idx, np.stack([a, b], 1))
    model, select = run.reward.model, run.reward.select
    with torch.no_grad():
        target = select(gather_object(batch.next_objects, batch.goal[:, 0]))
        pred = select(model(batch.obs, batch.action))
        pred_cf = select(counterfactual_outputs(model, run.buffer, batch.obs, batch.action, run.config.reward.counterfactuals, np.random.default_rng(1), batch.next_objects))
    factual = ((target - pred) ** 2).sum(-1).mean()
    observed = ((target[:, None] - pred_cf) ** 2).sum(-1).mean()
    difference = ((pred[:, None] - pred_cf) ** 2).sum(-1).mean()
    return float(factual), float(observed), float(difference)


def factual_by_event(run, buffer, idx) -> dict[str, tuple[int, float]]:
    batch = buffer._batch(idx, buffer.goal[idx].astype(np.int64))
    with torch.no_grad():
        o = gather_object(batch.objects, batch.goal[:, 0]).numpy()
        o2 = gather_object(batch.next_objects, batch.goal[:, 0]).numpy()
        err = ((o2 - run.reward.model(batch.obs, batch.action).numpy()) ** 2).sum(-1)
    held, held2, up = o[:, 5] > 0.5, o2[:, 5] > 0.5, o2[:, 2] > o[:, 2] + 0.5
    events = {"A stacked": up, "grab A": ~held & held2, "hold A": held & held2 & ~up, "release A": held & ~held2 & ~up, "A free": ~held & ~held2 & ~up}
    return {name: (int(m.sum()), float(err[m].mean())) for name, m in events.items() if m.any()}


def main(run_dir: Path) -> None:
    torch.set_num_threads(1)
    run = load_run(run_dir)
    fresh = pilot_play(run.env, 3000, seed=7, pilot_fraction=1.0, noise=0.0, oracle_samples=0, policy=run.agent.act, buffer_config=run.config.buffer)
    run.load_buffer_state(torch.load(run_dir / BUFFER, weights_only=True))
    t, box, support = stackings(run.buffer)
    n_obj = run.buffer.objects.shape[1]
    other = np.array([next(k for k in range(n_obj) if k not in (j, s)) for j, s in zip(box, support)])
    print(f"{run_dir}: step {run.step}, {len(run.buffer)} stored transitions, {len(t)} stackings (raw, not normalised)")
    print("| goal of the stacking | factual error | COIL-Forward (observed) | prediction difference |")
    print("|---|---|---|---|")
    for name, b in (("B = the box it landed on", support), ("B = a third box", other)):
        print(f"| {name} | " + " | ".join(f"{v:.3f}" for v in rewards(run, t, box, b)) + " |")
    n = len(run.buffer)
    stored = factual_by_event(run, run.buffer, np.arange(max(0, n - 3000), n))
    new = factual_by_event(run, fresh, np.arange(len(fresh)))
    print("\n| event | factual error, last 3,000 stored (n) | factual error, 3,000 new steps of the policy (n) |")
    print("|---|---|---|")
    for name in [k for k in ("A stacked", "grab A", "hold A", "release A", "A free") if k in stored or k in new]:
        s, f = stored.get(name, (0, float("nan"))), new.get(name, (0, float("nan")))
        print(f"| {name} | {s[1]:.3f} ({s[0]}) | {f[1]:.3f} ({f[0]}) |")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
