"""Sweeps: the grid, what a sweep does with each run directory, the report (against the committed
campaign records), and ``coil sweep`` end to end on Ray Tune: a 2x2 grid, then a sweep stopped by
Ctrl-C and resumed."""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import coil.sweep
from coil.cli import main
from coil.config import NetConfig, RunConfig, SACConfig, TrainConfig
from coil.sweep import grid, grid_points, last_step, status, write_report
from coil.trainer import CHECKPOINT, load_checkpoint, train

RESULTS = Path(__file__).resolve().parents[1] / "benchmarks" / "results"
TINY = ["--eval-every", "100", "--eval-episodes", "1", "--net-hidden", "16", "--net-heads", "2", "--sac-batch-size", "32", "--sac-warmup-steps", "50"]


def tiny_base(steps=100) -> RunConfig:
    return RunConfig(
        train=TrainConfig(steps=steps, eval_every=100, eval_episodes=1),
        sac=SACConfig(warmup_steps=50, batch_size=32),
        net=NetConfig(hidden=16, heads=2),
    )


def test_the_grid_is_every_method_seed_and_number_of_objects_first_seeds_first(tmp_path):
    runs = grid(tiny_base(), tmp_path / "sweep", grid_points(["coil-forward", "coil-sf"], [0, 1, 0], [3, 4]))
    assert list(runs) == [
        "3obj-coil-forward-s0", "3obj-coil-sf-s0", "3obj-coil-forward-s1", "3obj-coil-sf-s1",
        "4obj-coil-forward-s0", "4obj-coil-sf-s0", "4obj-coil-forward-s1", "4obj-coil-sf-s1",
    ]  # fmt: skip
    config = runs["4obj-coil-sf-s1"]
    assert (config.train.method, config.train.seed, config.train.num_objects) == ("coil-sf", 1, 4)
    assert config.train.out == str((tmp_path / "sweep" / "4obj-coil-sf-s1").resolve())
    assert dataclasses.replace(config, train=tiny_base().train) == tiny_base()  # nothing else changed
    with pytest.raises(ValueError, match="TrainConfig.method must be one of"):
        grid(tiny_base(), tmp_path, grid_points(["coil-fwd"], [0], [3]))


def test_a_sweep_skips_finished_runs_resumes_unfinished_ones_and_refuses_another_config(tmp_path):
    config = grid(tiny_base(steps=100), tmp_path, grid_points(["coil-forward"], [0], [3]))["3obj-coil-forward-s0"]
    assert status(config) == "new"
    train(config)
    assert status(config) == "finished"
    longer = dataclasses.replace(config, train=dataclasses.replace(config.train, steps=200))
    assert status(longer) == "resume"  # a new target extends the run from its checkpoint
    (Path(config.train.out) / CHECKPOINT).unlink()
    assert status(longer) == "new"  # a record without its checkpoint (a fresh clone) starts again
    other = dataclasses.replace(config, sac=dataclasses.replace(config.sac, gamma=0.9))
    with pytest.raises(ValueError, match=r"another config \(sac.gamma is 0.95 there, 0.9 here\)"):
        status(other)


def test_fresh_success_evaluates_a_finished_run_on_unused_seeds_once_and_keeps_it(tmp_path, monkeypatch):
    monkeypatch.setattr(coil.sweep, "FRESH_EPISODES", 3)
    config = grid(tiny_base(steps=100), tmp_path, grid_points(["coil-forward"], [0], [3]))["3obj-coil-forward-s0"]
    train(config)
    run = Path(config.train.out)
    scores = coil.sweep.fresh_success(run)
    cached = json.loads((run / "eval_fresh.json").read_text())
    assert (cached["step"], cached["episodes"], cached["first_seed"]) == (100, 3, 50_000)
    assert scores == (cached["deterministic"], cached["sampled"]) and all(0.0 <= s <= 1.0 for s in scores)
    (run / CHECKPOINT).unlink()
    assert coil.sweep.fresh_success(run) == scores  # read back, not evaluated again
    (run / "eval_fresh.json").unlink()
    assert coil.sweep.fresh_success(run) is None  # nothing to evaluate: the report shows "-"


def one_line_error(capsys, code: int) -> str:
    out, err = capsys.readouterr()
    assert code == 2 and err.count("\n") == 1 and "coil sweep: error:" in err, (code, out, err)
    return err


def test_bad_input_is_a_one_line_error_before_anything_runs(tmp_path, capsys):
    out = tmp_path / "sweep"
    assert "invalid choice: 'coil-fwd'" in one_line_error(capsys, main(["sweep", "--method", "coil-fwd", "--out", str(out)]))
    assert "--cpus" in one_line_error(capsys, main(["sweep", "--cpus", "2", "--address", "auto", "--out", str(out)]))
    assert "needs 3 CPUs (--threads)" in one_line_error(capsys, main(["sweep", "--cpus", "2", "--threads", "3", "--out", str(out)]))
    assert not out.exists()
    assert main(["train", "--steps", "100", *TINY, "--out", str(out / "3obj-coil-forward-s0"), "--quiet"]) == 0
    capsys.readouterr()
    err = one_line_error(capsys, main(["sweep", "--method", "coil-forward", "--steps", "100", *TINY, "--sac-gamma", "0.9", "--out", str(out)]))
    assert "3obj-coil-forward-s0 holds a run with another config (sac.gamma is 0.95 there, 0.9 here)" in err
    assert not (out / "tune").exists()  # Ray never started


def test_every_config_field_is_an_option_of_coil_sweep_and_the_grid_fields_take_lists():
    from coil.cli import GRID, SECTIONS, build_parser, option_name

    sweep_parser = build_parser()._subparsers._group_actions[0].choices["sweep"]
    actions = {s: a for a in sweep_parser._actions for s in a.option_strings}
    for section, cls in SECTIONS.items():
        for f in dataclasses.fields(cls):
            if (section, f.name) != ("train", "env_id"):
                assert option_name(section, f.name) in actions
    assert all(actions[option_name("train", name)].nargs == "+" for name in GRID)


@pytest.mark.parametrize(
    ("stem", "title", "methods", "command"),
    [
        (
            "stacking_box_v0_x1.5",
            "Stacking Box",
            ("coil-forward", "coil-sf", "sparse-gt", "forward-curiosity", "sid", "rnd", "oracle"),
            "python benchmarks/stacking_box.py --object-scale 1.5 --env coil/StackingBox-v0",
        ),
        ("magnetic_blocks", "Magnetic Blocks", ("coil-sf", "coil-forward"), "python benchmarks/magnetic_blocks.py"),
    ],
)
def test_the_report_of_the_committed_run_records_is_the_committed_report(tmp_path, stem, title, methods, command):
    table = write_report(RESULTS / f"{stem}_runs", tmp_path / stem, title, command, methods, fresh=True)
    assert table in (RESULTS / f"{stem}.md").read_text()
    for suffix in (".md", ".csv"):
        assert (tmp_path / f"{stem}{suffix}").read_text() == (RESULTS / f"{stem}{suffix}").read_text()
    assert (tmp_path / f"{stem}.png").stat().st_size > 10_000


def sweep(out: Path, home: Path, *options: str) -> subprocess.Popen:
    """``coil sweep`` in its own process group, as a terminal runs it (Ctrl-C reaches the group)."""
    command = [sys.executable, "-m", "coil.cli", "sweep", *options, *TINY, "--out", str(out)]
    with (out.parent / f"{out.name}.log").open("a") as log:
        return subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, env={**os.environ, "HOME": str(home)}, start_new_session=True)


def finished(process: subprocess.Popen, out: Path) -> tuple[int, dict | None, str]:
    """The exit status and the summary JSON printed last (Tune's progress comes before it)."""
    code = process.wait(timeout=600)
    log = (out.parent / f"{out.name}.log").read_text()
    summary = json.loads(log[log.rindex("\n{") + 1 :]) if code == 0 else None
    return code, summary, log


def steps_of(run_dir: Path) -> list[int]:
    with (run_dir / "metrics.csv").open() as f:
        return [int(r["step"]) for r in csv.DictReader(f)]


def tune_steps(out: Path, name: str) -> list[list[int]]:
    """The steps each Tune experiment in ``out/tune`` was told of for the run ``name``."""
    experiments = sorted((out / "tune").glob("sweep-*"))
    return [[json.loads(line)["step"] for line in (e / name / "result.json").read_text().splitlines()] for e in experiments if (e / name).exists()]


def test_coil_sweep_runs_a_grid_on_ray_tune_then_stops_on_ctrl_c_and_resumes(tmp_path):
    pytest.importorskip("ray.tune", reason="the sweep extra (ray[tune]) is not installed")
    home = tmp_path / "home"
    home.mkdir()

    # a 2x2 grid: every run directory complete, every evaluation reported to Tune, the report written
    out = tmp_path / "grid"
    grid_options = ["--method", "coil-forward", "coil-sf", "--seed", "0", "1", "--steps", "300"]
    code, summary, log = finished(sweep(out, home, *grid_options), out)  # its time is in docs/sweeps.md, not asserted
    assert code == 0, log
    names = ["3obj-coil-forward-s0", "3obj-coil-sf-s0", "3obj-coil-forward-s1", "3obj-coil-sf-s1"]
    assert summary["started"] == names and summary["unfinished"] == [] and summary["failed"] == {}
    for name in names:
        assert steps_of(out / name) == [100, 200, 300]
        assert load_checkpoint(out / name / CHECKPOINT)["step"] == 300
        assert json.loads((out / name / "eval_stochastic.json").read_text())["step"] == 300
        assert tune_steps(out, name) == [[100, 200, 300]]
    report = (out / "sweep.md").read_text()
    assert "| 3 | coil-forward | 2 | - |" in report and "| 3 | coil-sf | 2 | - |" in report and (out / "sweep.png").exists()

    # the same command again: every run finished, nothing trained, Ray not even started
    before = {name: (out / name / CHECKPOINT).read_bytes() for name in names}
    code, summary, log = finished(sweep(out, home, *grid_options), out)
    assert code == 0 and summary["skipped"] == names and summary["started"] == summary["resumed"] == []
    assert all((out / name / CHECKPOINT).read_bytes() == before[name] for name in names)
    assert len(list((out / "tune").glob("sweep-*"))) == 1

    # a longer sweep stopped by Ctrl-C once both runs have a checkpoint: they stop there, resumable
    out = tmp_path / "interrupted"
    long_options = ["--method", "coil-forward", "--steps", "800", "--seed", "0", "1"]  # the seeds last: a third is added below
    process = sweep(out, home, *long_options)
    names = ["3obj-coil-forward-s0", "3obj-coil-forward-s1"]
    while not all((out / name / CHECKPOINT).exists() for name in names) and process.poll() is None:
        time.sleep(0.1)
    os.killpg(process.pid, signal.SIGINT)
    code, _, log = finished(process, out)
    assert code == 130 and "the same command resumes them" in log, log
    stopped = {name: load_checkpoint(out / name / CHECKPOINT)["step"] for name in names}
    assert all(100 <= step < 800 for step in stopped.values()), stopped
    kept = {name: (out / name / "metrics.csv").read_text().splitlines()[: 1 + stopped[name] // 100] for name in names}

    # again, with a new seed: the stopped runs continue from their checkpoints, the new one starts
    code, summary, log = finished(sweep(out, home, *long_options, "2"), out)
    assert code == 0, log
    assert summary["resumed"] == names and summary["started"] == ["3obj-coil-forward-s2"] and summary["unfinished"] == []
    for name in names:
        assert steps_of(out / name) == list(range(100, 900, 100))  # every evaluation once
        assert (out / name / "metrics.csv").read_text().splitlines()[: len(kept[name])] == kept[name]  # the evaluations before the stop kept
        _, second = tune_steps(out, name)
        assert second == list(range(stopped[name] + 100, 900, 100))  # the resumed trial starts after its checkpoint
    assert steps_of(out / "3obj-coil-forward-s2") == list(range(100, 900, 100))
    assert last_step(out / "3obj-coil-forward-s2") == 800
    assert not (home / ".ray").exists() and not (home / "ray_results").exists()  # Ray kept out of the home directory
