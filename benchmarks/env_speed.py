"""Environment speed, measured side by side in one run (timings on a shared CPU are noisy).

Compares steps per second, with uniformly random actions and resets included, of

- coil's StackingBox (4 objects), made with ``gym.make`` as a user makes it, and unwrapped;
- Gymnasium's ``LunarLanderContinuous-v3``, another Box2D environment, made the same way;
- a raw Box2D loop over the same bodies (same world, walls, boxes and cursor) that only sets the
  cursor's velocity, steps the world and reads every body's position and velocity into NumPy:
  the cost of the physics alone, which no wrapper can beat.

The rounds are interleaved and the ratios are medians over rounds. Usage::

    python benchmarks/env_speed.py [--seconds 1.0] [--rounds 5] [--out benchmarks/results/env_speed.json]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import coil  # noqa: F401  (registers the environments)
from coil.envs import physics, stacking_box

BATCH = 1000  # steps between clock reads


def env_loop(env, seconds: float, seed: int) -> float:
    """Steps per second of ``env`` under random actions, resetting when an episode ends."""
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, (BATCH,) + env.action_space.shape).astype(np.float32)
    env.reset(seed=seed)
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for a in actions:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()
        steps += BATCH
    return steps / (time.perf_counter() - start)


def raw_stacking_world(num_objects: int, seed: int):
    """StackingBox's bodies, built as the env builds them, without any of the env's rules."""
    rng = np.random.default_rng(seed)
    world = physics.make_world(stacking_box.ARENA_HALF)
    half = stacking_box.BOX_HALF
    bodies = []
    for k in range(num_objects):
        body = world.CreateDynamicBody(
            position=(-2.0 + 1.2 * k, float(rng.uniform(-2, 2))),
            fixedRotation=True,
            allowSleep=False,
            linearDamping=stacking_box.FLOOR_DAMPING,
            bullet=True,
        )
        body.CreatePolygonFixture(
            box=(half, half),
            density=stacking_box.BOX_DENSITY,
            categoryBits=physics.CATEGORY_OBJECT,
            maskBits=physics.CATEGORY_WALL | physics.CATEGORY_OBJECT,
        )
        bodies.append(body)
    agent = world.CreateDynamicBody(position=(0.0, 0.0), fixedRotation=True, allowSleep=False)
    agent.CreateCircleFixture(
        radius=stacking_box.AGENT_RADIUS,
        density=1.0,
        categoryBits=physics.CATEGORY_AGENT,
        maskBits=physics.CATEGORY_WALL,
    )
    return world, agent, bodies + [agent]


def raw_loop(num_objects: int, seconds: float, seed: int) -> float:
    world, agent, bodies = raw_stacking_world(num_objects, seed)
    rng = np.random.default_rng(seed)
    velocities = [tuple(v) for v in rng.uniform(-2, 2, (BATCH, 2))]
    dt, vel_it, pos_it = stacking_box.DT, physics.VELOCITY_ITERATIONS, physics.POSITION_ITERATIONS
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for v in velocities:
            agent.linearVelocity = v
            world.Step(dt, vel_it, pos_it)
            rows = []
            for b in bodies:
                p, u = b.position, b.linearVelocity
                rows.append((p.x, p.y, u.x, u.y))
            np.array(rows)
        steps += BATCH
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=1.0, help="time per measurement")
    parser.add_argument("--rounds", type=int, default=5, help="interleaved rounds")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "env_speed.json")
    args = parser.parse_args()

    cases = {
        "StackingBox-4 (gym.make)": lambda s: env_loop(gym.make("coil/StackingBox-v0", num_objects=4), args.seconds, s),
        "StackingBox-4 (unwrapped)": lambda s: env_loop(
            gym.make("coil/StackingBox-v0", num_objects=4).unwrapped, args.seconds, s
        ),
        "LunarLanderContinuous-v3 (gym.make)": lambda s: env_loop(gym.make("LunarLanderContinuous-v3"), args.seconds, s),
        "raw Box2D loop, StackingBox-4 bodies": lambda s: raw_loop(4, args.seconds, s),
    }
    rates = {name: [] for name in cases}
    for r in range(args.rounds):
        for name, run in cases.items():
            rates[name].append(run(r))

    sb, sb_raw = rates["StackingBox-4 (gym.make)"], rates["StackingBox-4 (unwrapped)"]
    lunar, raw = rates["LunarLanderContinuous-v3 (gym.make)"], rates["raw Box2D loop, StackingBox-4 bodies"]
    ratios = {
        "StackingBox / LunarLanderContinuous (both gym.make)": statistics.median(a / b for a, b in zip(sb, lunar)),
        "StackingBox cost per step / raw loop's (gym.make)": statistics.median(b / a for a, b in zip(sb, raw)),
        "StackingBox cost per step / raw loop's (unwrapped)": statistics.median(b / a for a, b in zip(sb_raw, raw)),
    }
    result = {
        "command": "python benchmarks/env_speed.py " + f"--seconds {args.seconds} --rounds {args.rounds}",
        "machine": f"{platform.machine()}, {platform.python_implementation()} {platform.python_version()}",
        "steps_per_second_median": {k: round(statistics.median(v)) for k, v in rates.items()},
        "ratios_median": {k: round(v, 2) for k, v in ratios.items()},
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    width = max(map(len, rates))
    for name, v in rates.items():
        print(f"{name:<{width}}  {statistics.median(v):>9,.0f} steps/s")
    for name, v in ratios.items():
        print(f"{name:<{width}}  {v:>9.2f}x")


if __name__ == "__main__":
    main()
