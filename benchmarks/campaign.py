"""A resumable campaign of ``coil train`` runs: every method, several seeds, two runs at a time.

Shared by ``stacking_box.py`` and ``magnetic_blocks.py``. Each run is a run directory
``benchmarks/results/<stem>_runs/<N>obj-<method>-s<seed>/`` whose config.json and metrics.csv are
committed. Its checkpoint.pt and replay buffer (buffer.pt, tens of MB) stay in the work tree,
git-ignored, so that a later session on the same work tree resumes it exactly with ``coil train
--resume DIR --steps N``; a run with no checkpoint (a fresh clone) starts again from step 0. Runs go ``--jobs`` at a time (one torch thread
each) until they reach ``--steps`` or the deadline, when they stop at their last checkpoint.
``--report`` only aggregates what exists into ``benchmarks/results/<stem>.{csv,md,png}`` (and
evaluates each finished run once more with sampled actions, cached in its ``eval_stochastic.json``). The stem
is the campaign's name, or ``<name>_x<S>`` for a campaign at ``--object-scale S`` (objects S times
the env's default size: its own runs, table and figure).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import signal
import subprocess
import sys
import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coil.cli import draw_curves

RESULTS = Path(__file__).parent / "results"
BASELINES = ("sparse-gt", "forward-curiosity", "sid", "rnd")


@dataclass(frozen=True)
class Campaign:
    name: str  # the script benchmarks/<name>.py; results go to benchmarks/results/<stem>.* and <stem>_runs/
    env_id: str
    title: str
    coil_methods: tuple[str, ...] = ("coil-forward", "coil-sf")
    baselines: tuple[str, ...] = BASELINES
    object_scale: float = 1.0  # every run's --object-scale
    upper_bounds: tuple[str, ...] = ()  # methods with privileged rewards (the simulator oracle): one seed, after every first seed

    @property
    def stem(self) -> str:
        return self.name if self.object_scale == 1.0 else f"{self.name}_x{self.object_scale:g}"

    @property
    def runs(self) -> Path:
        return RESULTS / f"{self.stem}_runs"

    def run_dir(self, n: int, method: str, seed: int) -> Path:
        return self.runs / f"{n}obj-{method}-s{seed}"

    def plan(self, objects: list[int], coil_seeds: int, baseline_seeds: int) -> list[tuple[int, str, int]]:
        """(objects, method, seed) in the order they should run: every method's first seed first."""
        jobs = []
        for n in objects:
            for seed in range(max(coil_seeds, baseline_seeds)):
                for method in self.coil_methods + self.baselines:
                    if seed < (coil_seeds if method in self.coil_methods else baseline_seeds):
                        jobs.append((n, method, seed))
                if seed == 0:
                    jobs += [(n, method, 0) for method in self.upper_bounds]
        return jobs

    def command(self, n: int, method: str, seed: int, steps: int, eval_every: int) -> list[str]:
        path = self.run_dir(n, method, seed)
        coil = [sys.executable, "-m", "coil.cli", "train"]
        if (path / "checkpoint.pt").exists():
            return coil + ["--resume", str(path), "--steps", str(steps), "--quiet"]
        return coil + [
            self.env_id, "--method", method, "--num-objects", str(n), "--seed", str(seed), "--steps", str(steps),
            "--eval-every", str(eval_every), "--object-scale", f"{self.object_scale:g}", "--threads", "1", "--save-buffer", "true",
            "--out", str(path), "--quiet",
        ]  # fmt: skip


def last_step(path: Path) -> int:
    metrics = path / "metrics.csv"
    if not metrics.exists():
        return 0
    rows = list(csv.DictReader(metrics.open()))
    return int(float(rows[-1]["step"])) if rows else 0


def run_all(campaign: Campaign, jobs, steps: int, eval_every: int, workers: int, deadline: float) -> None:
    todo = [j for j in jobs if last_step(campaign.run_dir(*j)) < steps]
    running: list[tuple[subprocess.Popen, tuple]] = []
    while (todo or running) and time.time() < deadline:
        while todo and len(running) < workers:
            job = todo.pop(0)
            path = campaign.run_dir(*job)
            log = path.parent / f"{path.name}.log"
            log.parent.mkdir(parents=True, exist_ok=True)
            proc = subprocess.Popen(campaign.command(*job, steps, eval_every), stdout=log.open("a"), stderr=subprocess.STDOUT)
            running.append((proc, job))
            print(f"started {path.name} at step {last_step(path)}", flush=True)
        time.sleep(5)
        for proc, job in list(running):
            if proc.poll() is not None:
                running.remove((proc, job))
                print(f"finished {campaign.run_dir(*job).name} (exit {proc.returncode}) at step {last_step(campaign.run_dir(*job))}", flush=True)
    for proc, job in running:  # out of time: stop at the last checkpoint
        proc.send_signal(signal.SIGTERM)
        proc.wait()
        print(f"stopped {campaign.run_dir(*job).name} at step {last_step(campaign.run_dir(*job))}", flush=True)


def sampled_success(path: Path, steps: int) -> float:
    """A finished run's final success rate with actions sampled from its policy instead of its mean
    (``coil eval --stochastic``, the training evaluation's 50 episodes), cached in the run directory
    as ``eval_stochastic.json`` for the checkpoint's step, the run's last, ``steps``."""
    cache = path / "eval_stochastic.json"
    cached = json.loads(cache.read_text()) if cache.exists() else None
    if cached is None or cached["step"] != steps:
        # run from the campaign's folder, so the record names the run, not this checkout's absolute path
        out = subprocess.run([sys.executable, "-m", "coil.cli", "eval", path.name, "--stochastic"], cwd=path.parent, capture_output=True, text=True, check=True).stdout
        cache.write_text(out)
        cached = json.loads(out)
    return cached["success_rate"]


def report(campaign: Campaign) -> None:
    runs = sorted(p for p in campaign.runs.glob("*obj-*-s*") if (p / "metrics.csv").exists())
    rows, sampled = [], defaultdict(list)  # sampled: (objects, method) -> finished seeds' sampled-action success
    finished = set()  # (objects, method, seed) of the runs at their last step
    configs = {}  # run -> its train config
    for path in runs:
        config = configs[path] = json.loads((path / "config.json").read_text())["train"]
        if last_step(path) >= config["steps"]:
            finished.add((config["num_objects"], config["method"], config["seed"]))
            sampled[(config["num_objects"], config["method"])].append(sampled_success(path, config["steps"]))
        for r in csv.DictReader((path / "metrics.csv").open()):
            rows.append(
                {
                    "objects": config["num_objects"],
                    "method": config["method"],
                    "seed": config["seed"],
                    "step": int(float(r["step"])),
                    "success_rate": float(r["success_rate"]),
                    "interaction_fraction": float(r["interaction_fraction"]),
                    "holding_a_fraction": float(r["holding_a_fraction"]) if r.get("holding_a_fraction") else "",
                    "wall_s": float(r["wall_s"]),
                }
            )
    if not rows:
        print("no runs yet")
        return
    with (RESULTS / f"{campaign.stem}.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)

    curves = defaultdict(lambda: defaultdict(list))  # (objects, method) -> seed -> [(step, success)]
    for r in rows:
        curves[(r["objects"], r["method"])][r["seed"]].append((r["step"], r["success_rate"]))
    lines = [
        "| objects | method | seeds finished | under way (seed: step, success) | final success (mean, min-max) | best success (mean) | final, sampled actions |",
        "|---|---|---|---|---|---|---|",
    ]
    for (n, method), seeds in sorted(curves.items()):
        done = {seed: c for seed, c in seeds.items() if (n, method, seed) in finished}
        running = ", ".join(f"s{seed}: {c[-1][0]:,}, {c[-1][1]:.2f}" for seed, c in seeds.items() if seed not in done) or "-"
        finals = [c[-1][1] for c in done.values()]
        bests = [max(s for _, s in c) for c in done.values()]
        final = f"{np.mean(finals):.2f} ({min(finals):.2f}-{max(finals):.2f})" if done else "-"
        best = f"{np.mean(bests):.2f}" if done else "-"
        mean_sampled = f"{np.mean(sampled[(n, method)]):.2f}" if sampled[(n, method)] else "-"
        lines.append(f"| {n} | {method} | {len(done)} | {running} | {final} | {best} | {mean_sampled} |")
    scale = "" if campaign.object_scale == 1.0 else f" --object-scale {campaign.object_scale:g}"
    size = "" if campaign.object_scale == 1.0 else f", objects {campaign.object_scale:g} times the default size"
    (RESULTS / f"{campaign.stem}.md").write_text(
        f"{campaign.title}{size}, evaluation success rate (50 episodes, deterministic policy, random goals);\n"
        "success columns over the finished seeds (their last evaluation, their best one, and the last checkpoint evaluated\n"
        "with actions sampled from the policy); seeds still training show their latest evaluation.\n"
        f"Produced by `python benchmarks/{campaign.name}.py{scale}`.\n\n" + "\n".join(lines) + "\n"
    )
    print("\n".join(lines))
    plot(campaign, configs)


def plot(campaign: Campaign, configs: dict[Path, dict]) -> None:
    """``<stem>.png``: one panel per number of objects (the paper's Figure 3 layout), one curve per
    method, the mean over its seeds with a band from the lowest to the highest. ``configs``: each
    run's train config."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels, steps = defaultdict(list), 0  # objects -> [(run, method)]; the longest run's target
    for path, config in configs.items():
        panels[config["num_objects"]].append((path, config["method"]))
        steps = max(steps, config["steps"])
    methods = campaign.coil_methods + campaign.baselines + campaign.upper_bounds
    colors = {method: f"C{i}" for i, method in enumerate(methods)}  # the same colour in every panel
    fig, axes = plt.subplots(1, len(panels), figsize=(6.5 * len(panels), 4.2), sharey=True, squeeze=False)
    size = "" if campaign.object_scale == 1.0 else f", objects {campaign.object_scale:g}x"
    for ax, (n, members) in zip(axes[0], sorted(panels.items())):
        draw_curves(ax, [path for path, _ in members], [method for _, method in members], colors)
        ax.set_xlim(0, steps * 1.02)
        ax.set_title(f"{campaign.title}, {n} objects{size}")
    fig.tight_layout()
    fig.savefig(RESULTS / f"{campaign.stem}.png", dpi=120)
    plt.close(fig)


def main(campaign: Campaign, description: str, steps: int, objects: list[int]) -> None:
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--objects", type=int, nargs="+", default=objects)
    parser.add_argument("--steps", type=int, default=steps)
    parser.add_argument("--eval-every", type=int, default=5_000)
    parser.add_argument("--coil-seeds", type=int, default=3)
    parser.add_argument("--baseline-seeds", type=int, default=2)
    parser.add_argument("--jobs", type=int, default=2, help="runs at once (at most the cores)")
    parser.add_argument("--minutes", type=float, default=150.0, help="stop every run at its last checkpoint after this long")
    parser.add_argument("--object-scale", type=float, default=campaign.object_scale, help="object size relative to the env's default (its own runs and results)")
    parser.add_argument("--report", action="store_true", help="only aggregate the existing runs")
    args = parser.parse_args()
    campaign = dataclasses.replace(campaign, object_scale=args.object_scale)
    if not args.report:
        jobs = campaign.plan(args.objects, args.coil_seeds, args.baseline_seeds)
        run_all(campaign, jobs, args.steps, args.eval_every, args.jobs, time.time() + 60 * args.minutes)
    report(campaign)
