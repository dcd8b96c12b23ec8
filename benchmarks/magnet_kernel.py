"""The C++ magnet kernel against the plain NumPy reference, and its share of a Magnetic Blocks step.

Both decide the same thing (tests/test_magnet.py checks they agree) on random scenes of 4, 8 and
32 blocks (scenes of blocks laid side by side, so that a share of the pairs connect). The kernel is
called through coil's facade, as the environment calls it. All timings come from one run. Usage::

    python benchmarks/magnet_kernel.py [--out benchmarks/results/magnet_kernel.json]
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import timeit
from pathlib import Path

import gymnasium as gym
import numpy as np

import coil  # noqa: F401  (registers the environments)
from coil.envs import magnetic_blocks as mb
from coil.envs.magnet import find_connections

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import magnet_reference as ref  # noqa: E402

TOL = (mb.ANGLE_TOLERANCE, mb.GAP_TOLERANCE, mb.MIN_EDGE_OVERLAP)


def scene(n: int, rng: np.random.Generator) -> np.ndarray:
    """n blocks in pairs: each second block near a face of the first, slightly off."""
    squares = []
    while len(squares) < n:
        a = np.array([*rng.uniform(-3, 3, 2), rng.uniform(-math.pi, math.pi), mb.BLOCK_HALF])
        k = a[2] + rng.integers(4) * math.pi / 2
        normal = np.array([math.cos(k), math.sin(k)])
        b_xy = a[:2] + normal * (2 * mb.BLOCK_HALF + rng.uniform(0, 0.1)) + rng.normal(0, 0.1, 2)
        squares += [a, np.array([*b_xy, a[2] + rng.normal(0, 0.15), mb.BLOCK_HALF])]
    return np.stack(squares[:n])


def reference(squares: np.ndarray) -> list[tuple[int, int]]:
    found = []
    for i in range(len(squares)):
        for j in range(i + 1, len(squares)):
            if ref.connects(ref.pair_metrics(squares[i], squares[j]), squares[i], squares[j], *TOL):
                found.append((i, j))
    return found


def per_call(fn, seconds: float = 0.5) -> float:
    number, elapsed = 1, 0.0
    while elapsed < seconds:
        number *= 2
        elapsed = timeit.timeit(fn, number=number)
    return elapsed / number


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "magnet_kernel.json")
    args = parser.parse_args()
    rng = np.random.default_rng(0)

    speed = {}
    for n in (4, 8, 32):
        squares = scene(n, rng)
        assert reference(squares) == [tuple(p) for p in find_connections(squares, *TOL).pairs.tolist()]
        t_kernel = per_call(lambda: find_connections(squares, *TOL))
        t_ref = per_call(lambda: reference(squares))
        speed[n] = {"kernel_us": t_kernel * 1e6, "numpy_reference_us": t_ref * 1e6, "speedup": t_ref / t_kernel}

    share = {}
    for n in (4, 8):
        env = gym.make("coil/MagneticBlocks-v0", num_objects=n).unwrapped
        env.reset(seed=0)
        actions = iter(np.random.default_rng(1).uniform(-1, 1, (10**7, 4)))
        t_step = per_call(lambda: env.step(next(actions)))
        t_kernel = per_call(lambda: find_connections(env._pose[:, :4], env.angle_tolerance, env.gap_tolerance, env.min_edge_overlap))
        share[n] = {"env_step_us": t_step * 1e6, "kernel_us": t_kernel * 1e6, "kernel_share": t_kernel / t_step}

    result = {
        "command": "python benchmarks/magnet_kernel.py",
        "machine": f"{platform.machine()}, {platform.python_implementation()} {platform.python_version()}",
        "kernel_vs_numpy_reference": {str(k): {m: round(x, 2) for m, x in v.items()} for k, v in speed.items()},
        "kernel_share_of_unwrapped_env_step": {str(k): {m: round(x, 3) for m, x in v.items()} for k, v in share.items()},
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    for n, v in speed.items():
        print(f"{n:>2} blocks: kernel {v['kernel_us']:8.1f} us, NumPy reference {v['numpy_reference_us']:10.1f} us, {v['speedup']:7.0f}x")
    for n, v in share.items():
        print(f"MagneticBlocks-{n}: step {v['env_step_us']:.1f} us, kernel {v['kernel_us']:.1f} us ({100 * v['kernel_share']:.0f}%)")


if __name__ == "__main__":
    main()
