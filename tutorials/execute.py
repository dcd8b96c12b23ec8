"""Run the tutorials at their full budget and save each as a notebook with its outputs.

Each ``NN_name.py`` (the Jupytext source) is executed top to bottom in a fresh kernel, without
``COIL_SMOKE``, from this folder, and written to ``NN_name.ipynb`` with every output and figure,
so that a reader on a code host sees the pictures without running anything. Prints how long each
took. The test suite runs the same sources with ``COIL_SMOKE=1`` and checks that each notebook's
code cells still match its source.

    python tutorials/execute.py            # all of them
    python tutorials/execute.py 03 06      # the ones whose names start so
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import jupytext
import nbclient
import nbformat

HERE = Path(__file__).resolve().parent


def execute(source: Path) -> float:
    """Execute one tutorial and write its notebook; returns the seconds it took."""
    notebook = jupytext.read(source)
    notebook.metadata["jupytext"] = {"formats": "ipynb,py:percent"}
    start = time.perf_counter()
    nbclient.NotebookClient(notebook, timeout=None, kernel_name="python3", resources={"metadata": {"path": str(HERE)}}).execute()
    elapsed = time.perf_counter() - start
    nbformat.write(notebook, source.with_suffix(".ipynb"))
    return elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("prefixes", nargs="*", help="run only the tutorials whose names start with one of these")
    args = parser.parse_args()
    os.environ.pop("COIL_SMOKE", None)  # the full budget
    os.environ.pop("MPLBACKEND", None)  # the kernel's inline backend, so figures land in the notebook
    sources = sorted(p for p in HERE.glob("[0-9][0-9]_*.py") if not args.prefixes or p.name.startswith(tuple(args.prefixes)))
    for source in sources:
        print(f"{source.stem}: {execute(source) / 60:.1f} min", flush=True)


if __name__ == "__main__":
    main()
