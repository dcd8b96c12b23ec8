"""Stacking Box results (the paper's Figure 3, left): every method, several seeds, resumable.

Each run is a ``coil train`` run directory under ``benchmarks/results/stacking_box_runs/`` (its
config.json, metrics.csv and checkpoint.pt are committed, so a later session resumes it with
``coil train --resume``). Runs save their replay buffer next to the checkpoint (buffer.pt, tens of
MB, git-ignored): a session on the same work tree resumes exactly; one without it refills the
buffer from the current policy, which set a run back from 0.20 to 0.04 success once.
Runs go two at a time (one torch thread each) until they reach ``--steps`` or the deadline, when
they are stopped at their last checkpoint. ``--report`` only aggregates what exists into
``benchmarks/results/stacking_box.{csv,md,png}``. Usage::

    python benchmarks/stacking_box.py [--objects 3] [--steps 150000] [--minutes 150] [--report]
"""

from __future__ import annotations

import argparse
import csv
import json
import signal
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from coil.cli import plot_runs

RESULTS = Path(__file__).parent / "results"
RUNS = RESULTS / "stacking_box_runs"
COIL_METHODS = ("coil-forward", "coil-sf")
BASELINES = ("sparse-gt", "forward-curiosity", "sid", "rnd")


def plan(objects: list[int], coil_seeds: int, baseline_seeds: int) -> list[tuple[int, str, int]]:
    """(objects, method, seed) in the order they should run: every method's first seed first."""
    jobs = []
    for n in objects:
        for seed in range(max(coil_seeds, baseline_seeds)):
            for method in COIL_METHODS + BASELINES:
                if seed < (coil_seeds if method in COIL_METHODS else baseline_seeds):
                    jobs.append((n, method, seed))
    return jobs


def run_dir(n: int, method: str, seed: int) -> Path:
    return RUNS / f"{n}obj-{method}-s{seed}"


def last_step(path: Path) -> int:
    metrics = path / "metrics.csv"
    if not metrics.exists():
        return 0
    rows = list(csv.DictReader(metrics.open()))
    return int(float(rows[-1]["step"])) if rows else 0


def command(n: int, method: str, seed: int, steps: int, eval_every: int) -> list[str]:
    path = run_dir(n, method, seed)
    coil = [sys.executable, "-m", "coil.cli", "train"]
    if (path / "checkpoint.pt").exists():
        config = json.loads((path / "config.json").read_text())
        if config["train"]["steps"] != steps:  # asked for a longer run: raise its target
            config["train"]["steps"] = steps
            (path / "config.json").write_text(json.dumps(config, indent=2) + "\n")
        return coil + ["--resume", str(path), "--quiet"]
    return coil + [
        "coil/StackingBox-v0", "--method", method, "--num-objects", str(n), "--seed", str(seed),
        "--steps", str(steps), "--eval-every", str(eval_every), "--threads", "1", "--save-buffer", "true", "--out", str(path), "--quiet",
    ]


def run_all(jobs, steps: int, eval_every: int, workers: int, deadline: float) -> None:
    todo = [j for j in jobs if last_step(run_dir(*j)) < steps]
    running: list[tuple[subprocess.Popen, tuple]] = []
    while (todo or running) and time.time() < deadline:
        while todo and len(running) < workers:
            job = todo.pop(0)
            log = run_dir(*job).parent / f"{run_dir(*job).name}.log"
            log.parent.mkdir(parents=True, exist_ok=True)
            proc = subprocess.Popen(command(*job, steps, eval_every), stdout=log.open("a"), stderr=subprocess.STDOUT)
            running.append((proc, job))
            print(f"started {run_dir(*job).name} at step {last_step(run_dir(*job))}", flush=True)
        time.sleep(5)
        for proc, job in list(running):
            if proc.poll() is not None:
                running.remove((proc, job))
                print(f"finished {run_dir(*job).name} (exit {proc.returncode}) at step {last_step(run_dir(*job))}", flush=True)
    for proc, job in running:  # out of time: stop at the last checkpoint
        proc.send_signal(signal.SIGTERM)
        proc.wait()
        print(f"stopped {run_dir(*job).name} at step {last_step(run_dir(*job))}", flush=True)


def report() -> None:
    rows = []
    for path in sorted(RUNS.glob("*obj-*-s*")):
        if not (path / "metrics.csv").exists():
            continue
        config = json.loads((path / "config.json").read_text())["train"]
        for r in csv.DictReader((path / "metrics.csv").open()):
            rows.append(
                {
                    "objects": config["num_objects"],
                    "method": config["method"],
                    "seed": config["seed"],
                    "step": int(float(r["step"])),
                    "success_rate": float(r["success_rate"]),
                    "interaction_fraction": float(r["interaction_fraction"]),
                    "wall_s": float(r["wall_s"]),
                }
            )
    if not rows:
        print("no runs yet")
        return
    with (RESULTS / "stacking_box.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)

    curves = defaultdict(lambda: defaultdict(list))  # (objects, method) -> seed -> [(step, success)]
    for r in rows:
        curves[(r["objects"], r["method"])][r["seed"]].append((r["step"], r["success_rate"]))
    lines = [
        "| objects | method | seeds | steps (each seed) | final success (mean, min-max) | best success (mean) |",
        "|---|---|---|---|---|---|",
    ]
    for (n, method), seeds in sorted(curves.items()):
        finals = [c[-1][1] for c in seeds.values()]
        bests = [max(s for _, s in c) for c in seeds.values()]
        steps = ", ".join(f"{c[-1][0]:,}" for c in seeds.values())
        lines.append(
            f"| {n} | {method} | {len(seeds)} | {steps} | {np.mean(finals):.2f} ({min(finals):.2f}-{max(finals):.2f}) | {np.mean(bests):.2f} |"
        )
    (RESULTS / "stacking_box.md").write_text(
        "Stacking Box, evaluation success rate (50 episodes, deterministic policy, random goals).\n"
        "Produced by `python benchmarks/stacking_box.py`.\n\n" + "\n".join(lines) + "\n"
    )
    print("\n".join(lines))

    # one curve per method and number of objects: mean over seeds, band from lowest to highest
    plot_runs(sorted(p for p in RUNS.glob("*obj-*-s*") if (p / "metrics.csv").exists()), RESULTS / "stacking_box.png")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--objects", type=int, nargs="+", default=[3])
    parser.add_argument("--steps", type=int, default=150_000)
    parser.add_argument("--eval-every", type=int, default=5_000)
    parser.add_argument("--coil-seeds", type=int, default=3)
    parser.add_argument("--baseline-seeds", type=int, default=2)
    parser.add_argument("--jobs", type=int, default=2, help="runs at once (at most the cores)")
    parser.add_argument("--minutes", type=float, default=150.0, help="stop every run at its last checkpoint after this long")
    parser.add_argument("--report", action="store_true", help="only aggregate the existing runs")
    args = parser.parse_args()
    if not args.report:
        jobs = plan(args.objects, args.coil_seeds, args.baseline_seeds)
        run_all(jobs, args.steps, args.eval_every, args.jobs, time.time() + 60 * args.minutes)
    report()


if __name__ == "__main__":
    main()
