"""Fuzz of the environments: random, extreme and pilot actions with every invariant checked.

For each configuration (env, number of objects, object scale), N steps of mixed play: uniform
random actions, extreme ones (components up to +-1e6, which must act exactly as the clipped
action), and the scripted pilot with Gaussian noise (so that objects are held, stacked and
connected). After every step it checks:

- the observation lies in the observation space;
- no footprint reaches more than 0.02 world units into a wall;
- the snapshot (``get_state``) is accepted by ``set_state``, and restoring it then stepping the
  next action gives the same observation as the live env, within 1e-5 (exact replay);
- an extreme action steps exactly as its clipped version;
- Stacking Box: supports form stacks (no cycle, at most one box on a box), a stacked box sits at
  its support's x, y; Magnetic Blocks: connections are symmetric, the held flag matches ``info``.

Prints and writes counts per configuration to ``benchmarks/results/fuzz.json``::

    python benchmarks/fuzz.py [--steps 100000]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import coil  # noqa: F401
from coil.envs.pilots import pilot_for

RESULTS = Path(__file__).parent / "results"
CONFIGS = [
    ("coil/StackingBox-v1", 3, 1.0),
    ("coil/StackingBox-v1", 4, 1.0),
    ("coil/StackingBox-v1", 8, 1.0),
    ("coil/StackingBox-v1", 6, 1.5),
    ("coil/MagneticBlocks-v0", 4, 0.33),
    ("coil/MagneticBlocks-v0", 4, 0.66),
    ("coil/MagneticBlocks-v0", 4, 1.0),
    ("coil/MagneticBlocks-v0", 6, 0.66),
    ("coil/MagneticBlocks-v0", 8, 1.0),
]
PENETRATION = 0.02
REPLAY_TOLERANCE = 1e-5


def penetration(env) -> float:
    """How far the deepest footprint reaches beyond the arena's walls (0 if none does)."""
    u = env.unwrapped
    if hasattr(u, "_pose"):  # Magnetic Blocks: rotated squares
        x, y, angle = u._pose[:, 0], u._pose[:, 1], u._pose[:, 2]
        reach = u.half * (np.abs(np.cos(angle)) + np.abs(np.sin(angle)))
    else:
        x, y, reach = u._xy[:, 0], u._xy[:, 1], u.half
    return float(max(0.0, np.max(np.abs(x) + reach) - u.arena_half, np.max(np.abs(y) + reach) - u.arena_half))


def structure_errors(env, info) -> list[str]:
    u = env.unwrapped
    if "support" in info:
        support, held, errors = info["support"], info["held"], []
        for i in range(len(support)):
            seen, s = {i}, support[i]
            while s >= 0:
                if s in seen:
                    return ["support cycle"]
                seen.add(s)
                s = support[s]
            if support[i] >= 0 and i != held and not np.allclose(u._xy[i], u._xy[support[i]]):
                errors.append("stacked box off its support")
        on = support[support >= 0]
        if len(set(on.tolist())) != len(on):
            errors.append("two boxes on one box")
        return errors
    connected = info["connected"]
    errors = [] if np.array_equal(connected, connected.T) else ["asymmetric connections"]
    return errors + ([] if info["held"] == u._held else ["held flag"])


def fuzz(env_id: str, n: int, scale: float, steps: int, seed: int = 0) -> dict:
    env = gym.make(env_id, num_objects=n, object_scale=scale)
    replay = gym.make(env_id, num_objects=n, object_scale=scale)
    pilot, rng = pilot_for(env), np.random.default_rng(seed)
    counts = dict.fromkeys(["outside_space", "wall_penetration", "snapshot_refused", "replay_mismatch", "clip_mismatch", "structure"], 0)
    worst_penetration, worst_replay, first = 0.0, 0.0, {}
    obs, _ = env.reset(seed=seed)
    replay.reset(seed=seed)
    episode, mode, start = 0, "random", time.perf_counter()
    for t in range(steps):
        dims = env.action_space.shape
        if mode == "pilot":
            action = np.clip(pilot(obs) + rng.normal(0.0, 0.3, dims), -1, 1).astype(np.float32)
        else:
            action = rng.uniform(-1, 1, dims).astype(np.float32)
        extreme = rng.random() < 0.1
        if extreme:
            action = (np.sign(rng.uniform(-1, 1, dims)) * 10.0 ** rng.uniform(0, 6, dims)).astype(np.float32)
        state = env.unwrapped.get_state()
        obs, _, terminated, truncated, info = env.step(action)
        problems = []
        if not env.observation_space.contains(obs):
            problems.append("outside_space")
        depth = penetration(env)
        worst_penetration = max(worst_penetration, depth)
        if depth > PENETRATION:
            problems.append("wall_penetration")
        if structure_errors(env, info):
            problems.append("structure")
        try:
            replay.unwrapped.set_state(state)
        except ValueError:
            problems.append("snapshot_refused")
        else:
            clipped = np.clip(action, -1, 1) if extreme else action
            again = replay.unwrapped.step(clipped)[0]
            gap = max(float(np.max(np.abs(again[k].astype(np.float64) - obs[k]))) for k in ("objects", "agent"))
            worst_replay = max(worst_replay, gap)
            if gap > REPLAY_TOLERANCE:
                problems.append("clip_mismatch" if extreme else "replay_mismatch")
        for p in problems:
            counts[p] += 1
            first.setdefault(p, {"reset_seed": seed + episode, "step_in_episode": int(t - episode * env.spec.max_episode_steps)})
        if terminated or truncated:
            episode += 1
            obs, _ = env.reset(seed=seed + episode)
            mode = "pilot" if rng.random() < 0.3 else "random"
    return {
        "env": env_id, "num_objects": n, "object_scale": scale, "steps": steps, **counts,
        "worst_penetration": round(worst_penetration, 4), "worst_replay_gap": float(f"{worst_replay:.3g}"),
        "first": first, "seconds": round(time.perf_counter() - start, 1),
    }  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100_000, help="steps per configuration")
    parser.add_argument("--out", type=Path, default=RESULTS / "fuzz.json")
    args = parser.parse_args()
    results = []
    for env_id, n, scale in CONFIGS:
        r = fuzz(env_id, n, scale, args.steps)
        violations = sum(r[k] for k in ("outside_space", "wall_penetration", "snapshot_refused", "replay_mismatch", "clip_mismatch", "structure"))
        print(f"{env_id} n={n} scale={scale:g}: {violations} violations in {r['steps']} steps {r}", flush=True)
        results.append(r)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"written to {args.out}; total violations: {sum(sum(r[k] for k in r if isinstance(r[k], int) and k not in ('num_objects', 'steps')) for r in results)}")


if __name__ == "__main__":
    main()
