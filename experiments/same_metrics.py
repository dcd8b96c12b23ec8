"""Do two runs log the same evaluations? Compares two run directories' metrics.csv value for value
in every column both files have, wall-clock columns aside (the regression check of a refactor),
and, where both have one, their final checkpoints tensor for tensor, bit for bit.

    python experiments/same_metrics.py OLD_RUN_DIR NEW_RUN_DIR

Exits 0 and prints "identical" when they agree, else lists every differing cell (and the largest
difference of every differing tensor) and exits 1.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import torch

from coil.trainer import named_tensors

WALL_CLOCK = ("steps_per_second", "wall_s")
CHECKPOINT = "checkpoint.pt"


def read(run_dir: Path) -> list[dict[str, str]]:
    with (run_dir / "metrics.csv").open() as f:
        return list(csv.DictReader(f))


def differences(old: list[dict[str, str]], new: list[dict[str, str]]) -> list[str]:
    if len(old) != len(new):
        return [f"{len(old)} rows against {len(new)}"]
    columns = [k for k in old[0] if k in new[0] and k not in WALL_CLOCK] if old else []
    return [f"row {i} {k}: {a[k]} != {b[k]}" for i, (a, b) in enumerate(zip(old, new)) for k in columns if a[k] != b[k]]


def checkpoint_differences(old: Path, new: Path) -> list[str]:
    a = dict(named_tensors(torch.load(old, map_location="cpu", weights_only=True)))
    b = dict(named_tensors(torch.load(new, map_location="cpu", weights_only=True)))
    if a.keys() != b.keys():
        return [f"checkpoint tensors differ: {sorted(a.keys() ^ b.keys())}"]
    out = []
    for name in a:
        x, y = a[name], b[name]
        if x.shape != y.shape:
            out.append(f"{name}: shape {tuple(x.shape)} != {tuple(y.shape)}")
        elif not torch.equal(x, y):
            out.append(f"{name}: max difference {(x.double() - y.double()).abs().max().item():.3g}")
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old", type=Path)
    parser.add_argument("new", type=Path)
    args = parser.parse_args()
    old, new = read(args.old), read(args.new)
    diff = differences(old, new)
    both = (args.old / CHECKPOINT).exists() and (args.new / CHECKPOINT).exists()
    if both:
        diff += checkpoint_differences(args.old / CHECKPOINT, args.new / CHECKPOINT)
    shared = [k for k in old[0] if k in new[0] and k not in WALL_CLOCK] if old and new else []
    print("\n".join(diff) if diff else f"identical: {len(old)} rows, columns {', '.join(shared)}" + (", and the checkpoints" if both else ""))
    return 1 if diff else 0


if __name__ == "__main__":
    sys.exit(main())
