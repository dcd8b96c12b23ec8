"""The test behind the default of half a gradient step per environment step (issue 29;
``--sac-updates-per-step 0.5``, the update-to-data ratio of HER's original setup) against one per
step, the default before, on Stacking Box with 3 objects, boxes 1.5x, 50,000 steps, 3 seeds.

For COIL-Forward the baseline is the committed campaign (benchmarks/results/stacking_box_v0_x1.5_runs/
3obj-coil-forward-s*, every setting the same but the update ratio); for other methods (COIL-SF's
committed runs used another ``sf_gamma``) this script trains the baseline too. Runs are resumable:
a finished run is skipped, an unfinished one resumed. Prints both, per seed, as the mean success
of the evaluations at 40,000, 45,000 and 50,000 steps (50 fixed episodes each)::

    python experiments/half_updates.py [--seeds 0 1 2] [--method coil-forward]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
from pathlib import Path

from coil.trainer import read_metrics

ROOT = Path(__file__).resolve().parent
BASELINE = ROOT.parent / "benchmarks" / "results" / "stacking_box_v0_x1.5_runs"
OUT = ROOT / "results" / "half_updates"
STEPS, LATE = 50_000, (40_000, 45_000, 50_000)


def late_success(run_dir: Path) -> float | None:
    rows = {int(r["step"]): r["success_rate"] for r in read_metrics(run_dir)} if (run_dir / "metrics.csv").exists() else {}
    return statistics.mean(rows[s] for s in LATE) if all(s in rows for s in LATE) else None


def train(method: str, seed: int, updates: float = 0.5) -> Path:
    out = OUT / (f"3obj-{method}-s{seed}" + ("" if updates == 0.5 else f"-updates{updates:g}"))
    if late_success(out) is not None:
        return out
    args = ["--resume", str(out), "--steps", str(STEPS)] if (out / "checkpoint.pt").exists() else [
        "--method", method, "--num-objects", "3", "--object-scale", "1.5", "--steps", str(STEPS),
        "--seed", str(seed), "--eval-every", "5000", "--threads", "1", "--sac-updates-per-step", str(updates), "--out", str(out),
    ]  # fmt: skip
    subprocess.run([str(Path(sys.executable).with_name("coil")), "train", "--quiet", *args], check=True)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--method", default="coil-forward")
    args = parser.parse_args()
    rows = []
    for seed in args.seeds:
        probe = late_success(train(args.method, seed))
        base_dir = BASELINE / f"3obj-{args.method}-s{seed}" if args.method == "coil-forward" else train(args.method, seed, updates=1.0)
        base = late_success(base_dir)
        rows.append((seed, base, probe))
        print(f"seed {seed}: updates/step 1: {base:.3f}, 0.5: {probe:.3f}", flush=True)
    done = [r for r in rows if r[1] is not None]
    print(f"mean over {len(done)} seeds: 1: {statistics.mean(r[1] for r in done):.3f}, 0.5: {statistics.mean(r[2] for r in done):.3f}")


if __name__ == "__main__":
    main()
