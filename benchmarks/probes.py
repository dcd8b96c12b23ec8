"""Single-seed probes of Stacking Box settings, kept as records: each probe's config.json and
metrics.csv under ``benchmarks/results/probes/<name>/`` (no checkpoints), drawn together.

``python benchmarks/probes.py --keep NAME RUN_DIR`` copies a finished (or stopped) ``coil train``
run's record in; ``python benchmarks/probes.py`` redraws ``benchmarks/results/probes.png`` from
the records listed in ``PROBES`` (name, label). Usage::

    python benchmarks/probes.py [--keep NAME RUN_DIR]
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from coil.cli import plot_runs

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


if __name__ == "__main__":
    main()
