"""Generalization of a pre-trained skill (the paper's Figure 4): zero-shot, fine-tuned, from scratch.

A run pre-trained on one setting (the paper: Magnetic Blocks, 4 objects, COIL-SF) is evaluated
zero-shot on four others (4 objects at scale 0.33 and 0.66, 6 at 1.0 and 0.66), then fine-tuned on
each (``--init-from``) and compared with training from scratch for the same number of steps on
that setting. Every run uses the pre-trained run's own config (method, networks, SAC, reward),
changing only the setting, seed, steps and directory; the runs are the trials of a sweep
(``coil.sweep.run_sweep``), resumable across sessions like the campaigns (see ``campaign.py``:
config.json and metrics.csv committed, checkpoint.pt and buffer.pt kept in the work tree). Usage::

    python benchmarks/generalization.py SOURCE_RUN [--steps 200000] [--seeds 1] [--minutes 150] [--jobs N | --address auto] [--report]

Results: ``benchmarks/results/<name>.{json,md,png}`` and ``<name>_runs/`` (``--name``, default
``generalization``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import torch

from campaign import RESULTS
from coil.config import RunConfig
from coil.plots import draw_curves, run_curves
from coil.sweep import last_step, run_sweep
from coil.trainer import CHECKPOINT, eval_envs, evaluate, load_agent, read_config, read_metrics

SETTINGS = ((4, 0.33), (4, 0.66), (6, 1.0), (6, 0.66))  # (objects, object scale), Figure 4 (a)-(d)
STARTS = ("fine-tuned", "scratch")


@dataclasses.dataclass(frozen=True)
class Transfer:
    """The runs of one source: (objects, scale, start, seed) for every setting and start."""

    source: Path
    name: str = "generalization"

    @property
    def runs(self) -> Path:
        return RESULTS / f"{self.name}_runs"

    def run_dir(self, n: int, scale: float, start: str, seed: int) -> Path:
        return self.runs / f"{n}obj-scale{scale:g}-{start}-s{seed}"

    def configs(self, seeds: int, steps: int, eval_every: int) -> dict[str, RunConfig]:
        """Every run by name: the source's config with the run's setting, seed, steps and
        directory, starting from the source's networks (``init_from``) when fine-tuned."""
        source, runs = read_config(self.source), {}
        for seed in range(seeds):
            for n, scale in SETTINGS:
                for start in STARTS:
                    path = self.run_dir(n, scale, start, seed)
                    train = dataclasses.replace(
                        source.train, num_objects=n, object_scale=scale, seed=seed, steps=steps, eval_every=eval_every,
                        threads=1, save_buffer=True, out=str(path.resolve()), init_from=str(self.source) if start == "fine-tuned" else None,
                    )  # fmt: skip
                    runs[path.name] = dataclasses.replace(source, train=train)
        return runs


def zero_shot(source: Path, episodes: int) -> dict[str, dict]:
    """The pre-trained policy, unchanged, on its own setting and on every other one."""
    torch.set_num_threads(1)
    agent, config, step = load_agent(source)
    own = (config.train.num_objects, config.train.object_scale)
    results = {}
    for n, scale in (own, *SETTINGS):
        results[f"{n}obj-scale{scale:g}"] = {
            "objects": n, "object_scale": scale, "episodes": episodes,
            **evaluate(agent, eval_envs(config.train, episodes, n, scale), episodes),
        }  # fmt: skip
    return {"source": str(source), "source_step": step, "settings": results}


def report(transfer: Transfer, zero: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lines = [
        f"Pre-trained run `{zero['source']}` ({zero['source_step']:,} steps), evaluation success rate "
        f"(deterministic policy, random goals). Produced by `python benchmarks/generalization.py {zero['source']}`.",
        "",
        "| objects | scale | zero-shot | fine-tuned: final (best) | from scratch: final (best) | steps (each seed) |",
        "|---|---|---|---|---|---|",
    ]
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5), sharey=True)
    for ax, (n, scale) in zip(axes.flat, SETTINGS):
        cells, steps = {}, []
        for start in STARTS:
            dirs = [p for p in sorted(transfer.runs.glob(f"{n}obj-scale{scale:g}-{start}-s*")) if last_step(p) > 0]
            curves = [read_metrics(p) for p in dirs]
            finals = [c[-1]["success_rate"] for c in curves]
            bests = [max(r["success_rate"] for r in c) for c in curves]
            cells[start] = f"{np.mean(finals):.2f} ({np.mean(bests):.2f})" if curves else "-"
            steps += [f"{int(c[-1]['step']):,}" for c in curves]
            if dirs:
                draw_curves(ax, run_curves(dirs))
        shot = zero["settings"][f"{n}obj-scale{scale:g}"]["success_rate"]
        ax.axhline(shot, color="gray", linestyle="--", label=f"zero-shot {shot:.2f}")
        ax.legend(fontsize=7)
        ax.set_title(f"{n} objects, scale {scale:g}")
        lines.append(f"| {n} | {scale:g} | {shot:.2f} | {cells['fine-tuned']} | {cells['scratch']} | {', '.join(steps) or '-'} |")
    own = next(iter(zero["settings"].values()))
    lines.insert(4, f"| {own['objects']} (pre-training) | {own['object_scale']:g} | {own['success_rate']:.2f} | | | |")
    fig.tight_layout()
    fig.savefig(RESULTS / f"{transfer.name}.png", dpi=110)
    plt.close(fig)
    (RESULTS / f"{transfer.name}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("source", type=Path, help="the pre-trained run directory")
    parser.add_argument("--name", default="generalization", help="results/<name>.* and results/<name>_runs/")
    parser.add_argument("--steps", type=int, default=200_000, help="steps of each fine-tuned and from-scratch run")
    parser.add_argument("--eval-every", type=int, default=10_000)
    parser.add_argument("--episodes", type=int, default=50, help="episodes of each zero-shot evaluation")
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--jobs", type=int, default=None, help="runs at once on this machine (default: one per core)")
    parser.add_argument("--address", default=None, help="run on an existing Ray cluster (auto, or HOST:PORT), as coil sweep --address")
    parser.add_argument("--minutes", type=float, default=150.0, help="stop every run at its last checkpoint after this long")
    parser.add_argument("--report", action="store_true", help="only aggregate the existing runs")
    args = parser.parse_args()
    transfer = Transfer(args.source, args.name)  # as given: fine-tuned runs' config.json name it so
    zero_path = RESULTS / f"{args.name}.json"
    zero = json.loads(zero_path.read_text()) if zero_path.exists() else None
    source_step = int(torch.load(args.source / CHECKPOINT, map_location="cpu", weights_only=True)["step"])
    if zero is None or (zero["source"], zero["source_step"]) != (str(args.source), source_step):
        start = time.time()
        zero = zero_shot(transfer.source, args.episodes)
        print(f"zero-shot evaluations in {time.time() - start:.0f} s")
        zero_path.parent.mkdir(parents=True, exist_ok=True)
        zero_path.write_text(json.dumps(zero, indent=2) + "\n")
    if not args.report:
        runs = transfer.configs(args.seeds, args.steps, args.eval_every)
        summary = run_sweep(runs, transfer.runs / "tune", address=args.address, cpus=args.jobs, time_budget_s=60 * args.minutes)
        print(json.dumps(summary, indent=2))
    report(transfer, zero)


if __name__ == "__main__":
    main()
