"""Pilot data with exact rewards and labels, the rank correlation, and the label analysis (Table 1)
against hand-computed values."""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest

import coil  # noqa: F401
from coil.analysis import format_table, pilot_play, reward_by_label, spearman
from coil.config import BufferConfig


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


def test_spearman_matches_a_direct_computation():

    rng = np.random.default_rng(0)
    x = rng.normal(size=200)
    y = x + rng.normal(size=200)
    # without ties, Spearman is Pearson on the ranks
    rx, ry = np.argsort(np.argsort(x)), np.argsort(np.argsort(y))
    assert spearman(x, y) == pytest.approx(np.corrcoef(rx, ry)[0, 1], abs=1e-12)
    assert spearman(x, x**3) == pytest.approx(1.0) and spearman(x, -x) == pytest.approx(-1.0)
    # ties share their average rank: a constant against anything has no correlation
    assert spearman(np.zeros(10), np.arange(10)) == 0.0
    assert spearman([0, 0, 1, 1], [0, 0, 1, 1]) == pytest.approx(1.0)


@pytest.mark.parametrize("env_id", ["coil/StackingBox-v1", "coil/MagneticBlocks-v0"])
def test_pilot_play_records_interactions_and_their_exact_reward(env_id):
    env = gym.make(env_id, num_objects=3)
    buf = pilot_play(env, 450, seed=0, pilot_fraction=1.0, oracle_samples=2)
    n = len(buf)
    onset, held_a, oracle = buf.extras["onset"][:n], buf.extras["held_a"][:n], buf.extras["oracle"][:n]
    assert n == 450 and onset.any() and held_a.any()
    assert np.isfinite(oracle).all() and (oracle >= 0).all()
    # an interaction begins where B's whereabouts matter for A: there the exact reward is positive
    assert (oracle[onset] > 0).all()
    # the flags agree with the observations: the held flag of A is column 5 (SB) or 7 (MB)
    goal_a = buf.goal[:n, 0]
    held_column = {"coil/StackingBox-v1": 5, "coil/MagneticBlocks-v0": 7}[env_id]
    np.testing.assert_array_equal(held_a, buf.next_objects[np.arange(n), goal_a, held_column] > 0.5)


def test_pilot_play_draws_counterfactuals_with_the_given_buffer_config():
    env = gym.make("coil/StackingBox-v1", num_objects=3)
    # B "moved" by zero noise is B put on the floor where it is: nothing changes while every box is on the floor
    still = BufferConfig(intervention="gaussian", noise_std=0.0)
    buf = pilot_play(env, 300, seed=0, pilot_fraction=1.0, oracle_samples=2, buffer_config=still)
    assert buf.config == dataclasses.replace(still, capacity=300)
    flat = (buf.objects[:300, :, 2] == 0).all(1) & (buf.next_objects[:300, :, 2] == 0).all(1)
    assert flat.sum() > 50
    np.testing.assert_array_equal(buf.extras["oracle"][:300][flat], 0.0)
    moved = pilot_play(env, 300, seed=0, pilot_fraction=1.0, oracle_samples=2)  # the default draws B from the buffer
    assert moved.extras["oracle"][:300][flat].max() > 0.1


def test_pilot_play_records_magnetic_blocks_labels_of_the_next_state():
    env = gym.make("coil/MagneticBlocks-v0", num_objects=3)
    buf = pilot_play(env, 300, seed=1, pilot_fraction=1.0, oracle_samples=0)
    names = env.unwrapped.LABELS
    labels = buf.extras["labels"][: len(buf)]
    assert labels.shape == (300, len(names)) and "oracle" not in buf.extras
    np.testing.assert_array_equal(labels[:, names.index("Grab-A")], buf.extras["held_a"][:300])
    onset = buf.extras["onset"][:300]
    assert onset.any() and labels[onset, names.index("Connect-AB")].all()
    # No-Event is exactly "no other label"
    np.testing.assert_array_equal(labels[:, 0], ~labels[:, 1:].any(axis=1))
