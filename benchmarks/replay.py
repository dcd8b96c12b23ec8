"""Exact replay of Magnetic Blocks over many episodes: the check of ``tests/test_replay.py`` at
scale. Mixed play (the scripted pilot with action noise 0.1, 0.3 or 0.6, or uniform random actions)
on 4 and 8 blocks at object scales 1.0, 0.33 and 0.66; from every snapshot, restore + one step must
repeat the original within 1e-5, and from 2 snapshots per episode so must the rest of the episode.
Writes ``benchmarks/results/replay.json``::

    python benchmarks/replay.py [--episodes 500]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_replay import replay_mismatches  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "replay.json")
    args = parser.parse_args()
    start = time.perf_counter()
    counts = replay_mismatches(args.episodes)
    counts["seconds"] = round(time.perf_counter() - start, 1)
    print(counts)
    args.out.write_text(json.dumps({"command": f"python benchmarks/replay.py --episodes {args.episodes}", **counts}, indent=2) + "\n")


if __name__ == "__main__":
    main()
