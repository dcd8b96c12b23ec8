"""What COIL-Forward's learned reward pays, while it learns, for grabbing A and for approaching it, beside the exact reward.

The learned reward beats the exact one (the simulator oracle) on Stacking Box: in the 2-box grab
diagnostic (0.479 against 0.384 on 8 seeds, better aim at every distance from A) and in the
campaign, where the oracle parks just outside A far more often (issue 30). At the end of training
the two rewards pay Grab-A and the stacking step alike (docs/results.md); this probe asks whether,
during training, the forward model's counterfactual error pays the grab and the approach more: a
curriculum toward A that the exact reward, about 0 wherever B cannot change A's future, does not give.

It trains ``--method`` (COIL-Forward) on the grab diagnostic's env (``experiments/grab_diagnostic.py``:
2 boxes side by side, 15,000 steps) and at every evaluation reads the reward of that checkpoint on
one fixed set of transitions: 20 episodes of the env's scripted pilot with action noise
0.3 (``coil.analysis.pilot_play``, first seed 30,000), in which the cursor flies to A, grabs it
and puts it on B, with the simulator's exact reward of each over 4 states of B beside it. Both
rewards are given relative to their own mean over the transitions labelled Stack-AB (A resting on B,
the lasting interaction), and averaged over the transitions after which the cursor
holds nothing and no event happens (label No-Event), by the cursor's distance from A's footprint
(``BANDS``; the first is the grab reach), and over the labels Grab-A and Place-AB.
Records ``experiments/results/shaping_probe/METHOD-sSEED/`` (config.json, metrics.csv,
shaping.csv; the checkpoint is not committed). Usage::

    python experiments/shaping_probe.py --seeds 0 1 [--method coil-forward] [--steps 15000]
    python experiments/shaping_probe.py --table [--method coil-forward]
"""

from __future__ import annotations

import argparse
import csv
import statistics
from pathlib import Path

import torch
from grab_diagnostic import run_config

from coil.analysis import pilot_play
from coil.envs import stacking_box as sb
from coil.sweep import last_step
from coil.trainer import CHECKPOINT, load_run, make_env, train

OUT = Path(__file__).resolve().parent / "results" / "shaping_probe"
PLAY_SEED, EPISODES = 30_000, 20
BANDS = ((0.0, 0.1), (0.1, 0.3), (0.3, 0.6), (0.6, 9.0))  # cursor to A's footprint, world units (0.1: v1's grab reach)
LABELS = ("Grab-A", "Place-AB", "Stack-AB")  # Stack-AB last: the unit
GROUPS = [f"gap_{lo}-{hi}" for lo, hi in BANDS] + list(LABELS)
HOLDING = sb.AGENT_COLUMNS.index("holding")
FIELDS = ["step"] + [f"{reward}_{key}" for reward in ("learned", "exact") for key in GROUPS] + [f"n_{key}" for key in GROUPS]


def pilot_data(config):
    """The fixed transitions every checkpoint's reward is read on (see the module's docstring)."""
    return pilot_play(make_env(config.train), EPISODES * 100, seed=PLAY_SEED, pilot_fraction=1.0, noise=0.3, oracle_samples=4, buffer_config=config.buffer)


def shaping(run_dir: Path, data) -> dict:
    """One row of shaping.csv: both rewards on ``data``, relative to their mean on Stack-AB, by band
    and by label; and the number of transitions in each (``n_`` keys)."""
    run = load_run(run_dir)
    run.reward.buffer = data  # counterfactual states of B drawn from the pilot's transitions
    batch = data.all_transitions()
    with torch.no_grad():
        learned = run.reward.raw(batch).cpu().numpy()
    exact, labels = batch.extras["oracle"].numpy(), batch.extras["labels"].numpy()
    names = list(sb.LABELS)
    a, rows = batch.goal[:, 0], torch.arange(len(batch.goal))
    gap = sb.footprint_gap((batch.next_agent[:, :2] - batch.next_objects[rows, a, :2]).numpy(), sb.BOX_HALF)
    free = (batch.next_agent[:, HOLDING] < 0.5).numpy() & labels[:, names.index("No-Event")]
    groups = {f"gap_{lo}-{hi}": free & (gap >= lo) & (gap < hi) for lo, hi in BANDS} | {name: labels[:, names.index(name)] for name in LABELS}
    row: dict = {"step": last_step(run_dir)}
    for reward, values in (("learned", learned), ("exact", exact)):
        top = float(values[groups["Stack-AB"]].mean())
        for key, mask in groups.items():
            row[f"{reward}_{key}"] = float(values[mask].mean() / top) if mask.any() else float("nan")
    row |= {f"n_{key}": int(mask.sum()) for key, mask in groups.items()}
    return row


def table(method: str) -> str:
    """The seeds' mean of every field by step, as Markdown."""
    runs = [list(csv.DictReader(path.open())) for path in sorted(OUT.glob(f"{method}-s*/shaping.csv"))]
    if not runs:
        return f"no records of {method} yet"
    keys = [key for key in FIELDS[1:] if not key.startswith("n_")]
    lines = [f"{method}, mean of {len(runs)} seeds, relative to Stack-AB:", "", "| step | " + " | ".join(keys) + " |", "|---" * (len(keys) + 1) + "|"]
    for k in range(min(len(r) for r in runs)):
        cells = [statistics.mean(float(r[k][key]) for r in runs if r[k][key] != "nan") if any(r[k][key] != "nan" for r in runs) else float("nan") for key in keys]
        lines.append(f"| {runs[0][k]['step']} | " + " | ".join(f"{c:.3f}" for c in cells) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--method", default="coil-forward")
    parser.add_argument("--steps", type=int, default=15_000)
    parser.add_argument("--table", action="store_true", help="only print the table of the records")
    args = parser.parse_args()
    if not args.table:
        torch.set_num_threads(1)
        data = None  # the same transitions for every seed, made once
        for seed in args.seeds:
            out = OUT / f"{args.method}-s{seed}"
            if last_step(out) >= args.steps:
                continue
            path = out / "shaping.csv"
            config = run_config("v1", seed, args.steps, [f"train.method={args.method}"], out)
            resume = (out / CHECKPOINT).exists()
            if not resume:
                out.mkdir(parents=True, exist_ok=True)
                with path.open("w", newline="") as f:
                    csv.DictWriter(f, fieldnames=FIELDS).writeheader()

            if data is None:
                data = pilot_data(config)

            def record(_row: dict, out: Path = out, path: Path = path, data=data) -> None:
                with path.open("a", newline="") as f:
                    csv.DictWriter(f, fieldnames=FIELDS).writerow(shaping(out, data))

            train(config, resume=resume, on_evaluation=record)
    print(table(args.method))


if __name__ == "__main__":
    main()
