"""The campaigns of the paper's Figure 3, every method with several seeds, as sweeps (``coil.sweep``).

Shared by ``stacking_box.py`` and ``magnetic_blocks.py``. A campaign is a grid of runs, each a run
directory ``benchmarks/results/<stem>_runs/<N>obj-<method>-s<seed>/`` trained as a Ray Tune trial
(one CPU each, every core of this machine or a Ray cluster with ``--address``). Their config.json,
metrics.csv and eval_stochastic.json are committed; checkpoint.pt and the replay buffer (buffer.pt,
tens of MB) stay in the work tree, git-ignored, so that running the campaign again on the same work
tree resumes every run where it stopped; a run with no checkpoint (a fresh clone) starts again from
step 0. ``--minutes`` stops every run at its last checkpoint after that long. ``--report`` only
aggregates what exists into ``benchmarks/results/<stem>.{csv,md,png}``. The stem is the campaign's
name, or ``<name>_x<S>`` for a campaign at ``--object-scale S`` (objects S times the env's default
size: its own runs, table and figure); ``--env`` with an older version of the env (``-v0``) adds
the version, ``<name>_v0[_x<S>]``, where the records made with it are kept.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

from coil.config import RunConfig, TrainConfig
from coil.sweep import grid, run_sweep, write_report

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
    upper_bounds: tuple[str, ...] = ()  # methods with privileged rewards (the simulator oracle): seeded as the baselines

    current_env: str | None = None  # the env's current id, when env_id is an older version (its own runs and results)

    @property
    def older_version(self) -> bool:
        return self.current_env not in (None, self.env_id)

    @property
    def stem(self) -> str:
        version = "_" + self.env_id.rsplit("-", 1)[1] if self.older_version else ""
        return self.name + version + ("" if self.object_scale == 1.0 else f"_x{self.object_scale:g}")

    @property
    def methods(self) -> tuple[str, ...]:
        """Every method of the campaign, in the order of its plan and of its figure's colours."""
        return self.coil_methods + self.baselines + self.upper_bounds

    @property
    def runs(self) -> Path:
        return RESULTS / f"{self.stem}_runs"

    def plan(self, objects: list[int], coil_seeds: int, baseline_seeds: int, methods: list[str] | None = None) -> list[tuple[int, str, int]]:
        """(objects, method, seed) in the order they should run: every method's first seed first
        (only ``methods``' runs, if given)."""
        jobs = []
        for n in objects:
            for seed in range(max(coil_seeds, baseline_seeds)):
                for method in self.methods:
                    if seed < (coil_seeds if method in self.coil_methods else baseline_seeds) and (methods is None or method in methods):
                        jobs.append((n, method, seed))
        return jobs

    def base(self, steps: int, eval_every: int) -> RunConfig:
        """Every run's config but for its method, seed and number of objects: the defaults."""
        train = TrainConfig(env_id=self.env_id, steps=steps, eval_every=eval_every, object_scale=self.object_scale, save_buffer=True, threads=1)
        return RunConfig(train=train)

    def report(self) -> str | None:
        scale = "" if self.object_scale == 1.0 else f" --object-scale {self.object_scale:g}"
        scale += f" --env {self.env_id}" if self.older_version else ""
        return write_report(self.runs, RESULTS / self.stem, self.title, f"python benchmarks/{self.name}.py{scale}", self.methods, fresh=True)


def main(campaign: Campaign, description: str, steps: int, objects: list[int]) -> None:
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--objects", type=int, nargs="+", default=objects)
    parser.add_argument("--steps", type=int, default=steps)
    parser.add_argument("--eval-every", type=int, default=5_000)
    parser.add_argument("--coil-seeds", type=int, default=3)
    parser.add_argument("--baseline-seeds", type=int, default=2)
    parser.add_argument("--methods", nargs="+", default=None, help="plan only these methods' runs (default: every method)")
    parser.add_argument("--jobs", type=int, default=None, help="runs at once on this machine (default: one per core)")
    parser.add_argument("--address", default=None, help="run on an existing Ray cluster (auto, or HOST:PORT), as coil sweep --address")
    parser.add_argument("--minutes", type=float, default=150.0, help="stop every run at its last checkpoint after this long")
    parser.add_argument("--object-scale", type=float, default=campaign.object_scale, help="object size relative to the env's default (its own runs and results)")
    parser.add_argument("--env", default=campaign.env_id, help="an older version of the env (its own runs and results: the records made with it)")
    parser.add_argument("--report", action="store_true", help="only aggregate the existing runs")
    args = parser.parse_args()
    if args.env.rsplit("-v", 1)[0] != campaign.env_id.rsplit("-v", 1)[0]:
        parser.error(f"--env must be a version of {campaign.env_id.rsplit('-v', 1)[0]}, got {args.env!r}")
    campaign = dataclasses.replace(campaign, object_scale=args.object_scale, env_id=args.env, current_env=campaign.env_id)
    if args.methods is not None and not set(args.methods) <= set(campaign.methods):
        parser.error(f"--methods must be among {', '.join(campaign.methods)}, got {' '.join(args.methods)}")
    if not args.report:
        runs = grid(campaign.base(args.steps, args.eval_every), campaign.runs, campaign.plan(args.objects, args.coil_seeds, args.baseline_seeds, args.methods))
        summary = run_sweep(runs, campaign.runs / "tune", address=args.address, cpus=args.jobs, time_budget_s=60 * args.minutes)
        print(json.dumps(summary, indent=2))
    print(campaign.report() or "no runs yet")
