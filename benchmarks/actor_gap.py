"""Diagnostic: does a Stacking Box run's actor take the action its critic values most?

Plays 20 episodes of the run's deterministic policy (random layouts and goals) and, at every step,
compares the critics' Q (min of the twins) of the policy's action with the best Q over a grid of
50 actions (x, y velocity in {-1, -0.5, 0, 0.5, 1}, grab off or on). By phase (A free, A held off
the boxes, A on B, A on another box, B on A) it prints the mean gap, the share of steps where the
grid beats the policy by more than 1, and the cosines of the policy's motion and of the grid's
best motion with B - A and with A - cursor (the way to A). Then, by step of the episode until A
is first held, the cursor's cosine with A - cursor and its distance from A. A critic that prefers
a motion the actor does not take points at the actor's optimisation; a critic that prefers none
points at the values it learned. Usage::

    python benchmarks/actor_gap.py RUN_DIR
"""

from __future__ import annotations

import itertools
import sys
from pathlib import Path

import numpy as np
import torch

from coil.rewards import pilot_play
from coil.trainer import load_run
from stacking_specificity import rests_on  # benchmarks/ is on the path when run as a script

GRID = torch.tensor([[vx, vy, g] for vx, vy, g in itertools.product((-1, -0.5, 0, 0.5, 1), (-1, -0.5, 0, 0.5, 1), (-1.0, 1.0))], dtype=torch.float32)


def cosine(move: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Per row, the cosine of the angle between ``move`` and ``direction`` (T, 2); 0 for a zero move."""
    return (move * direction).sum(1) / (np.linalg.norm(move, axis=1) * np.linalg.norm(direction, axis=1) + 1e-9)


def main(run_dir: Path) -> None:
    torch.set_num_threads(1)
    run = load_run(run_dir)
    agent = run.agent
    data = pilot_play(run.env, 2000, seed=7, pilot_fraction=1.0, noise=0.0, oracle_samples=0, policy=lambda o: agent.act(o, deterministic=True))
    n = len(data)
    goal = data.goal[:n].astype(np.int64)
    obs = data._batch(np.arange(n), goal).obs
    with torch.no_grad():
        q_policy = torch.min(*agent.critic(obs, agent.to_unit_action(torch.as_tensor(data.action[:n]))))  # (n,)
        q_grid = torch.stack([torch.min(*agent.critic(obs, agent.to_unit_action(a.expand(n, -1)))) for a in GRID], 1)  # (n, 50)
    best = q_grid.argmax(1)
    gap = (q_grid.max(1).values - q_policy).numpy()
    rows = np.arange(n)
    a, b = data.objects[rows, goal[:, 0]], data.objects[rows, goal[:, 1]]
    held, on_box = a[:, 5] > 0.5, a[:, 2] > 0.5
    to_b, to_a = b[:, :2] - a[:, :2], a[:, :2] - data.agent[:n, :2]  # from A to B, from the cursor to A
    print(f"{run_dir}: step {run.step}, {n} steps of the deterministic policy, success {(data.reward[:n].reshape(-1, 100) > 0).any(1).mean():.2f}")
    print("| phase | share of steps | mean Q(policy) | mean best-grid gap | share gap > 1 | cosine to B, policy | cosine to B, grid's best | cursor's cosine to A, policy | grid's best |")
    print("|---|---|---|---|---|---|---|---|---|")
    on_b = rests_on(a, b, run.env.unwrapped.half)
    b_on_a = rests_on(b, a, run.env.unwrapped.half) & (b[:, 5] < 0.5)  # the roles swapped
    phases = (("A free", ~held & ~on_box & ~b_on_a), ("A held, off the boxes", held & ~on_box), ("A on B", on_b), ("A on another box", on_box & ~on_b), ("B on A", b_on_a))
    for name, m in phases:
        if not m.any():
            continue
        cos_p = cosine(data.action[:n][m, :2], to_b[m]).mean()
        cos_g = cosine(GRID[best[m], :2].numpy(), to_b[m]).mean()
        cos_pa = cosine(data.action[:n][m, :2], to_a[m]).mean()
        cos_ga = cosine(GRID[best[m], :2].numpy(), to_a[m]).mean()
        print(f"| {name} | {m.mean():.2f} | {q_policy[m].mean():.2f} | {gap[m].mean():.2f} | {(gap[m] > 1).mean():.2f} | {cos_p:+.2f} | {cos_g:+.2f} | {cos_pa:+.2f} | {cos_ga:+.2f} |")
    # the approach, by step of the episode until A is first held
    episodes = n // 100
    held_ep = held[: episodes * 100].reshape(episodes, 100)
    before = np.cumsum(held_ep, axis=1) == 0  # (episodes, 100): A not yet held
    cos_a = cosine(data.action[: episodes * 100, :2], to_a[: episodes * 100]).reshape(episodes, 100)
    far = np.abs(to_a[: episodes * 100]).max(1).reshape(episodes, 100)
    print("\n| step of the episode | episodes not yet holding A | cursor's cosine to A, policy | median Chebyshev distance cursor-A |")
    print("|---|---|---|---|")
    for t in (0, 2, 5, 10, 20, 30, 50):
        m = before[:, t]
        if m.any():
            print(f"| {t} | {m.sum()} of {episodes} | {cos_a[m, t].mean():+.2f} | {np.median(far[m, t]):.2f} |")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
