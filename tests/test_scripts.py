"""The scripts of benchmarks/ and experiments/ are never run by the test suite (they take minutes
to hours), but each one must still import against today's coil: loading a script defines its
functions and runs its imports, which is where a renamed or moved name breaks it
(benchmarks/reward_vs_oracle.py failed so for four days)."""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCRIPTS = sorted((ROOT / "benchmarks").glob("*.py")) + sorted((ROOT / "experiments").glob("*.py"))
NAMES = {p.stem for p in SCRIPTS}  # as modules: a script's siblings import one another by these names


def test_there_are_scripts():
    assert len(SCRIPTS) > 10


@pytest.mark.filterwarnings("ignore:.*Overriding environment:UserWarning")  # a probe env registered again by a second load
@pytest.mark.parametrize("path", SCRIPTS, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_script_loads(path, monkeypatch):
    monkeypatch.syspath_prepend(str(path.parent))  # as `python path` would: its siblings import
    for name in [m for m in sys.modules if m in NAMES]:
        monkeypatch.delitem(sys.modules, name)  # a sibling loads again from this folder
    namespace = runpy.run_path(str(path), run_name="loaded_by_tests")
    assert callable(namespace.get("main")) or path.name == "campaign.py" and "Campaign" in namespace
