"""The ``coil`` command line."""

from __future__ import annotations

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
