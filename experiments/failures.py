"""Diagnostic: how do a Stacking Box run's failed evaluation episodes fail?

Plays the run's deterministic policy on the episodes :func:`coil.trainer.evaluate` uses (the same
seeds and goals, so its success rate is the run's evaluation at that checkpoint) and sorts every
episode by how far it got:

- **success**: A rested directly on B at some step;
- **A never picked up** (held, or grabbed and stacked within one step), split by the last step: the cursor holds B (the goal's pair the wrong way round), a third box, or nothing;
- **A picked up, never on B**, split by where A went: onto another box (the wrong box) or never onto any.

For each failure it also says whether the episode ended *stuck*: the cursor moved less than 0.05
world units over its last 20 steps (the deterministic policy at a fixed point, typically pressing
against a wall or a held box against a wall), or *dithering*: it kept moving but stayed within a
square of side 0.5 (the deterministic policy in a cycle, typically two states whose mean actions
point at each other, just off A's footprint), and whether it ended with *A under a box*: another box
stacked on A, which the grab then takes instead of A (the topmost box under the cursor), typically
a third box the cursor grabbed while passing over it on its way to A and dropped onto A at once
(the stacking rule). It prints a Markdown table, one row per class, with
the median step of the first grab of A and of the first success where they exist, then each failed
episode's seed, whether the cursor ended at a wall and its distance from A. With ``--field SEED``
it prints instead the deterministic policy's motion around A in that episode's first state, the
cursor (holding nothing) put at each point of a grid centred on A: one arrow per point, ``o`` where
the policy barely moves, ``[`` marking the left edge of A's footprint, so the point the policy
homes in on can be read against the footprint where a grab works. ``--fresh`` plays instead the
campaign report's episodes from seeds training never used (``coil.sweep.FRESH_SEED`` on, 200 of
them unless ``--episodes``). ``--replay`` reads instead the run's replay buffer (``buffer.pt``,
written with ``save_buffer``): how often it holds the goal's A under a box, and how many of its
transitions bury A or free it, the data the critics learn the burying grab's value from. Usage::

    python experiments/failures.py RUN_DIR [RUN_DIR ...] [--episodes 50] [--object-scale S] [--stochastic] [--fresh]
    python experiments/failures.py RUN_DIR --field 10019
    python experiments/failures.py RUN_DIR [RUN_DIR ...] --replay
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path

import numpy as np
import torch

from coil.envs.stacking_box import OBJECT_COLUMNS
from coil.sweep import FRESH_EPISODES, FRESH_SEED
from coil.trainer import BUFFER, EVAL_SEED, _load_buffer, load_agent, make_env

STUCK_STEPS, STUCK_DISTANCE, DITHER_EXTENT = 20, 0.05, 0.5


def classify(agent, env, seed: int, deterministic: bool = True) -> dict:
    """One episode of the policy (its mean action, or sampled) from ``env.reset(seed=seed)``: its
    class, whether it ended stuck, and the first steps at which A was held and A rested on B (None
    if never)."""
    obs, info = env.reset(seed=seed)
    a, b = (int(g) for g in obs["goal"])
    first_grab = first_success = None
    wrong_box, cursor, done, t = False, [obs["agent"][:2].copy()], False, 0
    support = int(info["support"][a])  # what A rests on (-1: the floor)
    while not done:
        obs, _, terminated, truncated, info = env.step(agent.act(obs, deterministic=deterministic))
        t += 1
        cursor.append(obs["agent"][:2].copy())
        # picked up: held after the step, or grabbed and stacked within it (then let go at once)
        if (info["held"] == a or int(info["support"][a]) not in (-1, support)) and first_grab is None:
            first_grab = t
        support = int(info["support"][a])
        if info["is_success"] and first_success is None:
            first_success = t
        wrong_box |= int(info["support"][a]) not in (-1, b)
        done = terminated or truncated
    path = np.asarray(cursor[-STUCK_STEPS - 1 :])
    stuck = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()) < STUCK_DISTANCE
    dithering = not stuck and float((path.max(0) - path.min(0)).max()) < DITHER_EXTENT
    if first_success is not None:
        kind = "success"
    elif first_grab is None:
        held = int(info["held"])
        kind = "A never picked up, cursor ends holding " + ("nothing" if held < 0 else "B" if held == b else "a third box")
    else:
        kind = "A picked up, put on another box" if wrong_box else "A picked up, never put on a box"
    to_a = float(np.abs(obs["objects"][a, :2] - obs["agent"][:2]).max())  # Chebyshev distance cursor-A at the end
    at_wall = bool(np.abs(obs["agent"][:2]).max() > env.unwrapped.arena_half - 0.15)
    failed = kind != "success"
    covered = bool((info["support"] == a).any())  # a box rests on A (held or not): the grab takes the top one
    return {"seed": seed, "kind": kind, "stuck": stuck and failed, "dithering": dithering and failed, "covered": covered and failed, "first_grab": first_grab, "first_success": first_success, "to_a": to_a, "at_wall": at_wall}


ARROWS = "→↗↑↖←↙↓↘"  # by angle, counterclockwise from +x


def motion_field(agent, env, seed: int, extent: float = 1.2, spacing: float = 0.1) -> str:
    """The deterministic policy's cursor motion around A in the first state of
    ``env.reset(seed=seed)``, one text row per grid row (top row: largest y)."""
    obs, _ = env.reset(seed=seed)
    a = int(obs["goal"][0])
    centre, half = obs["objects"][a, :2].copy(), env.unwrapped.half
    offsets = np.round(np.arange(-extent, extent + 1e-9, spacing), 6)
    lines = [f"A at {np.round(centre, 2)}, footprint half side {half:.3f}; rows: y - A_y, columns: x - A_x from {-extent} to {extent} by {spacing}"]
    for dy in offsets[::-1]:
        row = ""
        for dx in offsets:
            probe = {k: np.array(v, copy=True) for k, v in obs.items()}
            probe["agent"][:2] = centre + (dx, dy)
            vx, vy, _ = agent.act(probe, deterministic=True)
            arrow = "o" if np.hypot(vx, vy) < 0.2 else ARROWS[int(np.round(np.arctan2(vy, vx) / (np.pi / 4))) % 8]
            edge = max(abs(dx), abs(dy)) <= half and dx - spacing < -half
            row += ("[" if edge else " ") + arrow
        lines.append(f"{dy:+.1f}{row}")
    return "\n".join(lines)


def under_a_box(objects: np.ndarray) -> np.ndarray:
    """(n, N) bool from Stacking Box object rows (n, N, D): another box is stacked on box i (a
    stacked box takes the x, y of its support and sits a whole level higher). A held box over i,
    which the env's ``info["support"]`` also names, is not counted: it is not resting there. Checked
    against ``info["support"]`` on random-action episodes: equal at every step without a held box."""
    x, z = OBJECT_COLUMNS.index("x"), OBJECT_COLUMNS.index("z")
    same_xy = np.abs(objects[:, :, None, x : x + 2] - objects[:, None, :, x : x + 2]).max(-1) < 1e-4
    above = objects[:, None, :, z] > objects[:, :, None, z] + 0.5
    return (same_xy & above).any(-1)


def goal_a_under_a_box(objects: np.ndarray, next_objects: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(n,) bool each, for stored transitions: the goal's A under a box before the step, and after it."""
    rows, a = np.arange(len(goal)), goal[:, 0].astype(np.int64)
    return under_a_box(objects)[rows, a], under_a_box(next_objects)[rows, a]


def replay_burials(run: Path, saved: dict) -> str:
    """One Markdown table row: how ``run``'s saved replay buffer holds the goal's A under a box."""
    arrays = saved["arrays"]
    before, after = goal_a_under_a_box(arrays["objects"].numpy(), arrays["next_objects"].numpy(), arrays["goal"].numpy())
    return f"| {run} | {len(before)} | {before.mean():.3f} | {(~before & after).sum()} | {(before & ~after).sum()} |"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+", metavar="run", help="one or more run directories, each reported in turn")
    parser.add_argument("--episodes", type=int, default=None, help="evaluation episodes (default: the run's own eval_episodes)")
    parser.add_argument("--object-scale", type=float, default=None, help="box size (default: the run's own)")
    parser.add_argument("--stochastic", action="store_true", help="sample the policy's actions instead of taking its mean")
    parser.add_argument("--fresh", action="store_true", help=f"the report's {FRESH_EPISODES} episodes from seeds training never used (from {FRESH_SEED})")
    parser.add_argument("--field", type=int, default=None, metavar="SEED", help="print the policy's motion around A in this episode's first state instead")
    parser.add_argument("--replay", action="store_true", help=f"count A's burials in each run's replay ({BUFFER}) instead")
    args = parser.parse_args()
    torch.set_num_threads(1)
    if args.replay:
        buffers = {run: _load_buffer(run / BUFFER) for run in args.runs}  # the trainer's reader: format checked
        missing = [str(run) for run, saved in buffers.items() if saved is None]
        if missing:
            raise SystemExit(f"no readable {BUFFER} in {', '.join(missing)}: --replay reads runs trained with save_buffer")
        print("| run | transitions | steps with A under a box | transitions that bury A | that free A |")
        print("|---|---:|---:|---:|---:|")
        for run, saved in buffers.items():
            print(replay_burials(run, saved))
        return
    for k, run in enumerate(args.runs):
        if k:
            print()
        report(run, args)


def report(run: Path, args: argparse.Namespace) -> None:
    """Print how ``run``'s final checkpoint fails, as the command line's options ask."""
    agent, config, step = load_agent(run)
    if not config.train.env_id.startswith("coil/StackingBox-"):
        raise SystemExit(f"{run} is a {config.train.env_id} run; this diagnostic reads Stacking Box runs")
    env = make_env(config.train, object_scale=args.object_scale)
    if args.field is not None:
        print(motion_field(agent, env, args.field))
        return
    episodes = args.episodes or (FRESH_EPISODES if args.fresh else config.train.eval_episodes)
    first_seed = FRESH_SEED if args.fresh else EVAL_SEED  # the report's fresh episodes, or evaluate()'s
    results = [classify(agent, env, first_seed + k, not args.stochastic) for k in range(episodes)]
    kinds = Counter(r["kind"] for r in results)
    policy = "sampled actions" if args.stochastic else "deterministic policy"
    print(f"{run}: step {step}, {episodes} {'fresh' if args.fresh else 'evaluation'} episodes, {policy}, success {kinds['success'] / episodes:.2f}")
    print("| outcome | episodes | of which stuck at the end | dithering at the end | A under a box at the end | median step A first picked up | median step of first success |")
    print("|---|---|---|---|---|---|---|")
    never = "A never picked up, cursor ends holding"
    order = ("success", f"{never} nothing", f"{never} B", f"{never} a third box", "A picked up, never put on a box", "A picked up, put on another box")
    for kind in order:
        rows = [r for r in results if r["kind"] == kind]
        if not rows:
            continue
        grabs = [r["first_grab"] for r in rows if r["first_grab"] is not None]
        wins = [r["first_success"] for r in rows if r["first_success"] is not None]
        median = lambda xs: f"{np.median(xs):.0f}" if xs else "-"  # noqa: E731
        print(f"| {kind} | {len(rows)} | {sum(r['stuck'] for r in rows)} | {sum(r['dithering'] for r in rows)} | {sum(r['covered'] for r in rows)} | {median(grabs)} | {median(wins)} |")
    print("\nfailed episodes (seed: outcome, at the end: stuck, dithering or moving, A under a box or clear, cursor at a wall or not, Chebyshev distance cursor-A):")
    for r in results:
        if r["kind"] != "success":
            print(f"  {r['seed']}: {r['kind']}, {'stuck' if r['stuck'] else 'dithering' if r['dithering'] else 'moving'}, {'A under a box' if r['covered'] else 'A clear'}, {'at a wall' if r['at_wall'] else 'off the walls'}, {r['to_a']:.2f}")


if __name__ == "__main__":
    main()
