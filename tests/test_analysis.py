"""The label analysis (Table 1) against hand-computed means."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coil.analysis import format_table, reward_by_label


def test_means_per_overlapping_label_and_ratios_to_the_highest():
    rewards = np.array([1.0, 3.0, 5.0, 0.0])
    labels = np.array([[1, 0, 0], [1, 1, 0], [0, 1, 0], [1, 0, 0]], dtype=bool)
    rows = reward_by_label(rewards, labels, ("x", "y", "z"))
    assert [r["count"] for r in rows] == [3, 2, 0]
    assert rows[0]["mean_reward"] == pytest.approx(4 / 3) and rows[1]["mean_reward"] == pytest.approx(4.0)
    assert rows[0]["ratio_to_max"] == pytest.approx(1 / 3) and rows[1]["ratio_to_max"] == 1.0
    assert math.isnan(rows[2]["mean_reward"])
    table = format_table(rows)
    assert table.count("\n") == 4 and "| y | 2 | 4 | 1.000 |" in table


def test_labels_of_the_wrong_shape_are_rejected():
    with pytest.raises(ValueError, match="shape"):
        reward_by_label(np.zeros(3), np.zeros((3, 2), dtype=bool), ("a", "b", "c"))
