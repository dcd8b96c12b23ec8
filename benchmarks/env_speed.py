"""Environment speed, measured side by side in one run (timings on a shared CPU are noisy).

Compares steps per second, with uniformly random actions and resets included, of

- coil's StackingBox (4 objects) and MagneticBlocks (4 and 8 objects), made with ``gym.make`` as a
  user makes them, and unwrapped;
- Gymnasium's ``LunarLanderContinuous-v3``, another Box2D environment, made the same way;
- for each coil env, a raw Box2D loop over the very same bodies (the env's own world after a
  reset) that only drives the agent (StackingBox: sets its velocity; MagneticBlocks: applies a
  force and a torque), steps the world as the env does and reads every body's state into NumPy:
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
from coil.envs import magnetic_blocks, physics, stacking_box

BATCH = 1000  # steps between clock reads
COIL_CASES = [("coil/StackingBox-v1", 4), ("coil/MagneticBlocks-v0", 4), ("coil/MagneticBlocks-v0", 8)]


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


# the raw loops read bodies with the same direct accessors as the envs (coil.envs.physics)
POSITION, VELOCITY, ANGLE, SPIN = physics.get_position, physics.get_velocity, physics.get_angle, physics.get_spin
X, Y = physics.vec_x, physics.vec_y


def read_positions_and_velocities(bodies) -> np.ndarray:
    rows = []
    for b in bodies:
        p, v = POSITION(b), VELOCITY(b)
        rows.append((X(p), Y(p), X(v), Y(v)))
    return np.array(rows)


def read_poses_and_velocities(bodies) -> np.ndarray:
    rows = []
    for b in bodies:
        p, v = POSITION(b), VELOCITY(b)
        rows.append((X(p), Y(p), ANGLE(b), X(v), Y(v), SPIN(b)))
    return np.array(rows)


def raw_loop(env_id: str, num_objects: int, seconds: float, seed: int) -> float:
    """Steps per second of the env's own Box2D world, driven and read with no env logic."""
    env = gym.make(env_id, num_objects=num_objects).unwrapped
    env.reset(seed=seed)
    world, agent = env._world, env._agent
    rng = np.random.default_rng(seed)
    vel_it, pos_it = physics.VELOCITY_ITERATIONS, physics.POSITION_ITERATIONS
    if env_id == "coil/StackingBox-v1":  # boxes never turn: positions and velocities only
        bodies, read_state = env._boxes + [agent], read_positions_and_velocities
        velocities = [tuple(v) for v in rng.uniform(-1, 1, (BATCH, 2)) * stacking_box.MAX_SPEED]

        def drive(k):
            agent.linearVelocity = velocities[k]
            world.Step(stacking_box.DT, vel_it, pos_it)

    else:
        bodies, read_state = env._blocks + [agent], read_poses_and_velocities
        forces = [tuple(f) for f in rng.uniform(-1, 1, (BATCH, 2)) * magnetic_blocks.MAX_FORCE]
        torques = (rng.uniform(-1, 1, BATCH) * magnetic_blocks.MAX_TORQUE).tolist()
        h = magnetic_blocks.DT / magnetic_blocks.SUBSTEPS

        def drive(k):
            for _ in range(magnetic_blocks.SUBSTEPS):
                agent.ApplyForceToCenter(forces[k], True)
                agent.ApplyTorque(torques[k], True)
                world.Step(h, vel_it, pos_it)

    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for k in range(BATCH):
            drive(k)
            read_state(bodies)
        steps += BATCH
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=1.0, help="time per measurement")
    parser.add_argument("--rounds", type=int, default=5, help="interleaved rounds")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "env_speed.json")
    args = parser.parse_args()

    lunar = "LunarLanderContinuous-v3 (gym.make)"
    cases = {lunar: lambda s: env_loop(gym.make("LunarLanderContinuous-v3"), args.seconds, s)}
    for env_id, n in COIL_CASES:
        name = f"{env_id.split('/')[1].removesuffix('-v0')}-{n}"
        cases[f"{name} (gym.make)"] = lambda s, e=env_id, n=n: env_loop(gym.make(e, num_objects=n), args.seconds, s)
        cases[f"{name} (unwrapped)"] = lambda s, e=env_id, n=n: env_loop(
            gym.make(e, num_objects=n).unwrapped, args.seconds, s
        )
        cases[f"{name} raw Box2D loop"] = lambda s, e=env_id, n=n: raw_loop(e, n, args.seconds, s)

    rates = {name: [] for name in cases}
    for r in range(args.rounds):
        for name, run in cases.items():
            rates[name].append(run(r))

    ratios = {}
    for env_id, n in COIL_CASES:
        name = f"{env_id.split('/')[1].removesuffix('-v0')}-{n}"
        made, bare, raw = rates[f"{name} (gym.make)"], rates[f"{name} (unwrapped)"], rates[f"{name} raw Box2D loop"]
        ratios[f"{name} / LunarLanderContinuous (both gym.make)"] = statistics.median(
            a / b for a, b in zip(made, rates[lunar])
        )
        ratios[f"{name} cost per step / raw loop's (gym.make)"] = statistics.median(b / a for a, b in zip(made, raw))
        ratios[f"{name} cost per step / raw loop's (unwrapped)"] = statistics.median(b / a for a, b in zip(bare, raw))
    result = {
        "command": f"python benchmarks/env_speed.py --seconds {args.seconds} --rounds {args.rounds}",
        "machine": f"{platform.machine()}, {platform.python_implementation()} {platform.python_version()}",
        "steps_per_second_median": {k: round(statistics.median(v)) for k, v in rates.items()},
        "ratios_median": {k: round(v, 2) for k, v in ratios.items()},
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    width = max(map(len, list(rates) + list(ratios)))
    for name, v in rates.items():
        print(f"{name:<{width}}  {statistics.median(v):>9,.0f} steps/s")
    for name, v in ratios.items():
        print(f"{name:<{width}}  {v:>9.2f}x")


if __name__ == "__main__":
    main()
