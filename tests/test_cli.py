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
    assert result["env"] == "coil/StackingBox-v0" and result["episodes"] == 3
    assert result["success_rate"] == 1.0 and 0 < result["mean_steps_to_success"] < 100

    import pygame

    image = pygame.surfarray.array3d(pygame.image.load(str(strip)))
    assert image.shape[0] > image.shape[1] / 6 and np.std(image) > 5


def test_demo_rejects_a_bad_number_of_objects(capsys):
    assert main(["demo", "--num-objects", "12", "--episodes", "1"]) == 2
    assert "num_objects" in capsys.readouterr().err


def test_unknown_command_exits_with_usage():
    with pytest.raises(SystemExit) as exc:
        main(["fly"])
    assert exc.value.code == 2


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
