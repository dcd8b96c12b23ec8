"""Probe of the learner in the grab diagnostic (issue 30): SAC without the twin critics' pessimism.

coil's SAC takes the smaller of its two critics twice: in the critics' target (clipped double Q,
r + gamma (min Q_targ(s', a') - alpha log pi)) and in the actor's loss (alpha log pi - min Q(s,
a)). The minimum is below the mean by half the heads' disagreement, so it costs most where the two
heads disagree most. The grab diagnostic finds them disagreeing most at the edge of A's reach (the
heads' best directions 34 degrees apart at 0.35-0.6 from A's centre, against 26-32 farther out, on
8 seeds), exactly where "step in and grab" is worth more than "keep off". If the pessimism is what
smears the edge, a learner that averages the heads instead should reach and grab more precisely.

This patches ``coil.sac.twin_min``, which both losses call, for this process only, so that both
use the mean of the two heads (the target then being that of a single critic fitted twice, the
overestimation that clipped double Q guards against left in), then runs ``grab_diagnostic.py`` as usual (the record
goes to ``experiments/results/grab_diagnostic/mean-q/``, or ``--tag``'s). With ``--run`` it instead
trains, patched, the config of a campaign run (its ``config.json``; resumable, for up to
``--minutes``) in ``experiments/results/mean_q_campaign/`` under the run's name, and once finished
evaluates it on the campaign report's 200 fresh episodes (``coil.sweep.fresh_success``). Usage::

    python experiments/mean_q_probe.py --env v1 --seeds 0 1
    python experiments/mean_q_probe.py --run benchmarks/results/stacking_box_runs/3obj-oracle-s0 [--minutes 60]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import torch

import coil.sac
import grab_diagnostic
from coil.config import RunConfig
from coil.sweep import fresh_success
from coil.trainer import CHECKPOINT, train

CAMPAIGN_OUT = Path(__file__).resolve().parent / "results" / "mean_q_campaign"


def twin_mean(q1: torch.Tensor, q2: torch.Tensor) -> torch.Tensor:
    """In place of ``coil.sac.twin_min``: the mean of the twin critics' estimates."""
    return 0.5 * (q1 + q2)


class OutOfTime(Exception):
    pass


def train_campaign_run(source: Path, minutes: float | None) -> None:
    """``source``'s config, patched, in ``CAMPAIGN_OUT``; stops at a checkpoint after ``minutes``."""
    config = RunConfig.from_dict(json.loads((source / "config.json").read_text()))
    out = CAMPAIGN_OUT / source.name
    config = dataclasses.replace(config, train=dataclasses.replace(config.train, out=str(out)))
    deadline = None if minutes is None else time.monotonic() + 60 * minutes

    def stop_when_late(row: dict) -> None:  # called once each checkpoint is written
        if deadline is not None and time.monotonic() > deadline and row["step"] < config.train.steps:
            raise OutOfTime

    try:
        train(config, resume=(out / CHECKPOINT).exists(), on_evaluation=stop_when_late)
    except OutOfTime:
        print(f"{out.name}: stopped at a checkpoint after {minutes} minutes", flush=True)
        return
    print(out.name, "200 fresh episodes, deterministic / sampled:", fresh_success(out), flush=True)


def main() -> None:
    coil.sac.twin_min = twin_mean
    if "--run" in sys.argv:
        parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
        parser.add_argument("--run", type=Path, required=True, help="a campaign run's directory, whose config.json is trained")
        parser.add_argument("--minutes", type=float, default=None)
        args = parser.parse_args()
        train_campaign_run(args.run, args.minutes)
        return
    if "--tag" not in sys.argv:
        sys.argv += ["--tag", "mean-q"]
    grab_diagnostic.main()


if __name__ == "__main__":
    main()
