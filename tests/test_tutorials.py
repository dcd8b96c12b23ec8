"""Every tutorial runs end to end with COIL_SMOKE=1, and its .ipynb is in sync with its .py."""

from __future__ import annotations

from pathlib import Path

import jupytext
import nbclient
import pytest

TUTORIALS = sorted((Path(__file__).resolve().parents[1] / "tutorials").glob("[0-9][0-9]_*.py"))


def test_there_are_tutorials():
    assert TUTORIALS


@pytest.mark.parametrize("path", TUTORIALS, ids=lambda p: p.stem)
def test_tutorial_runs_in_smoke_mode(path, monkeypatch):
    monkeypatch.setenv("COIL_SMOKE", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    notebook = jupytext.read(path)
    client = nbclient.NotebookClient(notebook, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}})
    client.execute()  # raises CellExecutionError, with the cell and the traceback, on any error


@pytest.mark.parametrize("path", TUTORIALS, ids=lambda p: p.stem)
def test_paired_notebook_is_in_sync(path):
    ipynb = path.with_suffix(".ipynb")
    assert ipynb.exists(), f"{ipynb.name} is missing: run `jupytext --sync {path}`"
    source, paired = jupytext.read(path), jupytext.read(ipynb)
    cells = [(c.cell_type, c.source) for c in source.cells]
    assert cells == [(c.cell_type, c.source) for c in paired.cells], f"{ipynb.name} differs from {path.name}: run `jupytext --sync {path}`"
