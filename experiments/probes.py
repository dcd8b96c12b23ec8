"""Single-seed probes of Stacking Box settings, kept as records: each probe's config.json and
metrics.csv under ``experiments/results/probes/<name>/`` (no checkpoints), drawn together.

``python experiments/probes.py --keep NAME RUN_DIR`` copies a finished (or stopped) ``coil train``
run's record in; ``python experiments/probes.py`` redraws ``experiments/results/probes.png`` from
the records listed in ``PROBES`` (name, label), and ``experiments/results/probes_oracle.png`` from
``ORACLE_PROBES``, the SAC settings tried on the oracle reward with boxes 1.5x, beside the x1.5
campaign's oracle run with the defaults. Usage::

    python experiments/probes.py [--keep NAME RUN_DIR]
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from coil.plots import plot_runs

RESULTS = Path(__file__).parent / "results"
PROBES = [  # (record, label in the figure); each a single seed
    ("settle-change-s0", "settle + change batches (ninth session), s0"),
    ("hindsight-a-s0", "+ hindsight A (first A rule), s0"),
    ("hindsight-a-s1", "+ hindsight A (first A rule), s1"),
    ("hindsight-ab-s0", "+ hindsight A and B (the defaults), s0"),
    ("hindsight-ab-s1", "+ hindsight A and B (the defaults), s1"),
    ("big-boxes-s1", "the defaults, boxes 1.5x as large (--object-scale 1.5), s1"),
    ("hidden128-s1", "the defaults, layers 128 wide (--net-hidden 128), s1"),
]

ORACLE_DEFAULTS = Path(__file__).parents[1] / "benchmarks" / "results" / "stacking_box_v0_x1.5_runs" / "3obj-oracle-s0"  # the campaign's run, to 150,000 steps
ORACLE_PROBES = [  # (record, label): --method oracle --object-scale 1.5, seed 0, one option each
    ("oracle-target-entropy-6-x1.5-s0", "--sac-target-entropy -6"),
    ("oracle-hidden128-x1.5-s0", "--net-hidden 128"),
    ("oracle-gamma-0.9-x1.5-s0", "--sac-gamma 0.9"),
    ("oracle-mean-q-1-x1.5-s0", "--sac-mean-q-weight 1"),
    ("oracle-mean-episodes-0.25-x1.5-s0", "--sac-mean-episodes 0.25"),
    ("oracle-updates-per-step-2-x1.5-s0", "--sac-updates-per-step 2"),
    ("oracle-target-action-mean-x1.5-s0", "--sac-target-action mean"),
    ("oracle-fourier-4-x1.5-s0", "--net-fourier-octaves 4"),
    ("oracle-batch-512-x1.5-s0", "--sac-batch-size 512"),
]


def keep(name: str, run_dir: Path) -> Path:
    out = RESULTS / "probes" / name
    out.mkdir(parents=True, exist_ok=True)
    for f in ("config.json", "metrics.csv"):
        shutil.copy(run_dir / f, out / f)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--keep", nargs=2, metavar=("NAME", "RUN_DIR"), help="copy a run's record in first")
    args = parser.parse_args()
    if args.keep:
        print("kept", keep(args.keep[0], Path(args.keep[1])))
    kept = [(RESULTS / "probes" / name, label) for name, label in PROBES if (RESULTS / "probes" / name / "metrics.csv").exists()]
    png = plot_runs([d for d, _ in kept], RESULTS / "probes.png", [label for _, label in kept])
    print("wrote", png)
    oracle = [(ORACLE_DEFAULTS, "oracle, the defaults (x1.5 campaign)")]
    oracle += [(RESULTS / "probes" / name, label) for name, label in ORACLE_PROBES if (RESULTS / "probes" / name / "metrics.csv").exists()]
    png = plot_runs([d for d, _ in oracle], RESULTS / "probes_oracle.png", [label for _, label in oracle])
    print("wrote", png)


if __name__ == "__main__":
    main()
