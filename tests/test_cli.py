"""The ``coil`` command line."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from coil.cli import main


def test_demo_reports_the_pilots_success_and_saves_a_film_strip(tmp_path, capsys):
    strip = tmp_path / "strip.png"
    assert main(["demo", "--episodes", "3", "--num-objects", "3", "--frames", str(strip)]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["env"] == "coil/StackingBox-v1" and result["episodes"] == 3
    assert result["success_rate"] == 1.0 and 0 < result["mean_steps_to_success"] < 100

    import pygame

    image = pygame.surfarray.array3d(pygame.image.load(str(strip)))
    assert image.shape[0] > image.shape[1] / 6 and np.std(image) > 5


def test_demo_rejects_a_bad_number_of_objects(capsys):
    assert main(["demo", "--num-objects", "12", "--episodes", "1"]) == 2
    assert "num_objects" in capsys.readouterr().err


def test_unknown_command_is_a_one_line_usage_error(capsys):
    assert main(["fly"]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_every_config_field_is_an_option_of_coil_train():
    import dataclasses

    from coil.cli import SECTIONS, build_parser, option_name

    train_parser = build_parser()._subparsers._group_actions[0].choices["train"]
    options = {s for a in train_parser._actions for s in a.option_strings}
    for section, cls in SECTIONS.items():
        for f in dataclasses.fields(cls):
            if (section, f.name) != ("train", "env_id"):
                assert option_name(section, f.name) in options


def test_options_reach_the_config(tmp_path):
    from coil.cli import build_parser, config_from_args

    args = build_parser().parse_args(
        ["train", "coil/MagneticBlocks-v0", "--method", "sid", "--sac-gamma", "0.9", "--net-hidden", "32",
         "--reward-normalize", "false", "--sac-target-entropy", "none", "--out", str(tmp_path)]
    )
    config = config_from_args(args)
    assert config.train.env_id == "coil/MagneticBlocks-v0" and config.train.method == "sid"
    assert config.sac.gamma == 0.9 and config.net.hidden == 32 and config.reward.normalize is False
    assert config.sac.target_entropy is None and config.train.out == str(tmp_path)
    assert config.sac.tau == 0.005  # untouched fields keep their defaults


def test_a_bad_value_names_the_field(capsys):
    assert main(["train", "--sac-gamma", "2.0", "--quiet"]) == 2
    assert "SACConfig.gamma" in capsys.readouterr().err


def test_train_eval_plot_round_trip(tmp_path, capsys):
    run = tmp_path / "run"
    args = ["train", "--steps", "160", "--eval-every", "80", "--eval-episodes", "2", "--sac-warmup-steps", "50",
            "--sac-batch-size", "32", "--net-hidden", "16", "--net-heads", "2", "--out", str(run), "--quiet"]
    assert main(args) == 0
    trained = json.loads(capsys.readouterr().out)
    assert trained["step"] == 160 and (run / "success.png").exists()

    assert main(["eval", str(run), "--episodes", "2", "--num-objects", "5"]) == 0
    evaluated = json.loads(capsys.readouterr().out)
    assert evaluated["num_objects"] == 5 and 0.0 <= evaluated["success_rate"] <= 1.0  # same weights, more objects
    assert evaluated["policy"] == "deterministic" and evaluated["return"] >= 0.0  # Sparse-GT's return: steps in interaction
    assert main(["eval", str(run), "--episodes", "1", "--stochastic"]) == 0
    assert json.loads(capsys.readouterr().out)["policy"] == "stochastic"

    png = tmp_path / "curves.png"
    assert main(["plot", str(run), str(run), "--out", str(png)]) == 0
    assert png.exists() and png.stat().st_size > 1000
    assert json.loads(capsys.readouterr().out)["plot"] == str(png)

    assert main(["train", "--resume", str(run), "--quiet"]) == 0  # already complete: nothing to add
    assert json.loads(capsys.readouterr().out)["step"] == 160
    assert main(["train", "--resume", str(run), "--steps", "240", "--quiet"]) == 0  # extend it
    assert json.loads(capsys.readouterr().out)["step"] == 240
    with (run / "metrics.csv").open() as f:
        assert [int(r["step"]) for r in csv.DictReader(f)] == [80, 160, 240]
    assert json.loads((run / "config.json").read_text())["train"]["steps"] == 240
    assert main(["train", "--resume", str(run), "--steps", "320", "--sac-gamma", "0.9", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "only --steps" in err and "--sac-gamma" in err and err.count("\n") == 1
    assert main(["eval", str(tmp_path)]) == 2
    assert "not a coil run directory" in capsys.readouterr().err


def test_analyze_prints_the_label_table_of_a_magnetic_blocks_run_and_refuses_stacking_box(tmp_path, capsys):
    run = tmp_path / "mb"
    args = ["train", "coil/MagneticBlocks-v0", "--method", "coil-sf", "--steps", "120", "--eval-every", "120",
            "--eval-episodes", "1", "--sac-warmup-steps", "50", "--sac-batch-size", "32", "--net-hidden", "16",
            "--net-heads", "2", "--out", str(run), "--quiet"]
    assert main(args) == 0
    capsys.readouterr()
    assert main(["analyze", str(run), "--episodes", "2"]) == 0
    out = capsys.readouterr().out
    for label in ("No-Event", "Grab-A", "Connect-AB-Only", "Connect-BX"):
        assert f"| {label} |" in out
    with (run / "analysis.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [r["label"] for r in rows][0] == "No-Event" and sum(int(r["count"]) for r in rows) >= 300  # 2 x 150 steps, labels overlap

    sb = tmp_path / "sb"
    assert main(["train", "--steps", "60", "--eval-every", "60", "--eval-episodes", "1", "--sac-warmup-steps", "50",
                 "--net-hidden", "16", "--net-heads", "2", "--out", str(sb), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["analyze", str(sb), "--episodes", "1", "--oracle", "2"]) == 0
    out = capsys.readouterr().out
    assert "| Place-AB |" in out and "exact counterfactual reward" in out
    with (sb / "analysis.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert all(r["mean_oracle"] == "nan" or float(r["mean_oracle"]) >= 0 for r in rows)
    assert float(rows[0]["mean_oracle"]) >= 0  # No-Event: always seen in 100 steps

    plain = tmp_path / "pendulum"
    assert main(["train", "Pendulum-v1", "--method", "extrinsic", "--steps", "60", "--eval-every", "60", "--eval-episodes", "1",
                 "--sac-warmup-steps", "50", "--net-hidden", "16", "--out", str(plain), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["analyze", str(plain)]) == 2
    assert "has no state labels" in capsys.readouterr().err


TINY = ["--eval-every", "60", "--eval-episodes", "1", "--sac-warmup-steps", "50", "--sac-batch-size", "16", "--net-hidden", "16", "--net-heads", "2", "--quiet"]


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("cli") / "run"
    assert main(["train", "--steps", "60", "--out", str(run), *TINY]) == 0
    return run


def one_line_error(capsys, code: int) -> str:
    """The command failed with ``code`` and said why in one line on stderr, nothing on stdout."""
    out, err = capsys.readouterr()
    assert code == 2 and out == "" and err.count("\n") == 1 and "error:" in err, (code, out, err)
    return err


def copy_run(source, tmp_path):
    import shutil

    return shutil.copytree(source, tmp_path / "copy")


def test_unknown_env_and_a_file_as_out_are_one_line_errors_that_write_nothing(tmp_path, capsys):
    out = tmp_path / "never"
    assert "NoSuchEnv" in one_line_error(capsys, main(["train", "NoSuchEnv", "--out", str(out), *TINY]))
    assert not out.exists()
    file = tmp_path / "a-file"
    file.write_text("mine")
    assert "is a file" in one_line_error(capsys, main(["train", "--steps", "60", "--out", str(file), *TINY]))
    assert file.read_text() == "mine"


def test_eval_with_no_episodes_is_a_one_line_error(finished_run, capsys):
    capsys.readouterr()
    assert "at least 1" in one_line_error(capsys, main(["eval", str(finished_run), "--episodes", "0"]))


def test_eval_first_seed_chooses_the_episodes(finished_run, capsys, monkeypatch):
    from coil.envs import StackingBoxEnv

    seeds = []
    reset = StackingBoxEnv.reset

    def recorded(self, *, seed=None, options=None):
        seeds.append(seed)
        return reset(self, seed=seed, options=options)

    monkeypatch.setattr(StackingBoxEnv, "reset", recorded)
    capsys.readouterr()
    assert main(["eval", str(finished_run), "--episodes", "3", "--first-seed", "50000"]) == 0
    assert json.loads(capsys.readouterr().out)["first_seed"] == 50000 and seeds == [50000, 50001, 50002]
    seeds.clear()
    assert main(["eval", str(finished_run), "--episodes", "2"]) == 0  # training's own evaluation episodes
    assert json.loads(capsys.readouterr().out)["first_seed"] == 10000 and seeds == [10000, 10001]
    assert "at least 0" in one_line_error(capsys, main(["eval", str(finished_run), "--first-seed", "-1"]))


def test_resume_without_checkpoint_or_metrics_refuses_and_keeps_the_run(finished_run, tmp_path, capsys):
    capsys.readouterr()
    run = copy_run(finished_run, tmp_path)
    (run / "checkpoint.pt").rename(run / "elsewhere.pt")
    before = (run / "metrics.csv").read_text()
    assert "no checkpoint.pt" in one_line_error(capsys, main(["train", "--resume", str(run), "--steps", "120", "--quiet"]))
    assert (run / "metrics.csv").read_text() == before
    (run / "elsewhere.pt").rename(run / "checkpoint.pt")
    (run / "metrics.csv").write_text("step,success_rate\n60,zero\n")
    assert "garbled" in one_line_error(capsys, main(["train", "--resume", str(run), "--steps", "120", "--quiet"]))
    (run / "metrics.csv").unlink()
    assert "metrics.csv does not exist" in one_line_error(capsys, main(["train", "--resume", str(run), "--steps", "120", "--quiet"]))
    assert not (run / "metrics.csv").exists()


@pytest.mark.parametrize("damage", ["missing key", "wrong shape", "nan"])
def test_a_damaged_checkpoint_is_a_one_line_error_naming_it(finished_run, tmp_path, capsys, damage):
    import torch

    capsys.readouterr()
    run = copy_run(finished_run, tmp_path)
    state = torch.load(run / "checkpoint.pt", weights_only=True)
    actor = state["agent"]["actor"]
    key = next(iter(actor))
    if damage == "missing key":
        del actor[key]
    elif damage == "wrong shape":
        actor[key] = torch.zeros(3, 3)
    else:
        actor[key] = torch.full_like(actor[key], float("nan"))
    torch.save(state, run / "checkpoint.pt")
    err = one_line_error(capsys, main(["eval", str(run), "--episodes", "1"]))
    assert "checkpoint.pt" in err and ("NaN" in err if damage == "nan" else "does not fit" in err)
    before = (run / "metrics.csv").read_text()
    assert "checkpoint.pt" in one_line_error(capsys, main(["train", "--resume", str(run), "--steps", "120", "--quiet"]))
    assert (run / "metrics.csv").read_text() == before


def test_progress_in_a_log_file_is_a_few_lines_not_one_every_few_steps(tmp_path, capfd):
    from coil.config import NetConfig, RunConfig, SACConfig, TrainConfig
    from coil.trainer import train

    config = RunConfig(train=TrainConfig(steps=300, eval_every=300, eval_episodes=1, out=str(tmp_path / "run")), sac=SACConfig(warmup_steps=250, batch_size=16), net=NetConfig(hidden=16, heads=2))
    train(config, progress=True)  # stderr is not a terminal under pytest
    err = capfd.readouterr().err
    assert 1 <= err.count("\r") + err.count("\n") <= 4, err
