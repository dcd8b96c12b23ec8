"""Checks every registered coil environment must pass: Gymnasium's checker, determinism, pickling,
exact replay through get_state/set_state, input validation and rendering."""

from __future__ import annotations

import pickle
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import DependencyNotInstalled
from gymnasium.utils.env_checker import check_env

import coil

ENV_IDS = coil.ENV_IDS + ("coil/StackingBox-v0",)  # v0 stays registered for the records made with it
V0_IS_OUT_OF_DATE = "ignore:.*The environment coil/StackingBox-v0 is out of date:DeprecationWarning"
pytestmark = pytest.mark.filterwarnings(V0_IS_OUT_OF_DATE)


def rollout_actions(env, steps: int, seed: int) -> list[np.ndarray]:
    """Random actions with the grab column held for a while, so boxes get carried and dropped."""
    rng = np.random.default_rng(seed)
    actions, grab = [], 1.0
    for _ in range(steps):
        if rng.random() < 0.1:
            grab = -grab
        a = rng.uniform(-1, 1, env.action_space.shape)
        a[-1] = grab
        actions.append(a.astype(np.float32))
    return actions


def assert_obs_equal(o1, o2, atol=0.0):
    assert o1.keys() == o2.keys()
    for k in o1:
        np.testing.assert_allclose(o1[k], o2[k], atol=atol, rtol=0, err_msg=k)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gymnasium_check_env(env_id):
    check_env(gym.make(env_id, render_mode="rgb_array").unwrapped)


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("num_objects", [2, 8])
def test_check_env_across_sizes(env_id, num_objects):
    check_env(gym.make(env_id, num_objects=num_objects).unwrapped, skip_render_check=True)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_seeded_runs_are_identical(env_id):
    runs = []
    for _ in range(2):
        env = gym.make(env_id)
        obs, _ = env.reset(seed=123)
        trace = [obs]
        for a in rollout_actions(env, 150, seed=7):
            obs, r, term, trunc, info = env.step(a)
            trace.append(obs)
            if trunc:
                obs, _ = env.reset()
                trace.append(obs)
        runs.append(trace)
    for o1, o2 in zip(*runs):
        assert_obs_equal(o1, o2)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_different_seeds_differ(env_id):
    env = gym.make(env_id)
    o1, _ = env.reset(seed=1)
    o2, _ = env.reset(seed=2)
    assert not np.array_equal(o1["objects"], o2["objects"])


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_pickled_env_continues_identically(env_id):
    env = gym.make(env_id)
    env.reset(seed=3)
    actions = rollout_actions(env, 60, seed=3)
    for a in actions[:30]:
        env.step(a)
    clone = pickle.loads(pickle.dumps(env))
    for a in actions[30:]:
        o1, r1, *_ = env.step(a)
        o2, r2, *_ = clone.step(a)
        assert_obs_equal(o1, o2, atol=1e-5)
        assert r1 == r2
    # the pickled RNG is the original's too: the next episodes match
    assert_obs_equal(env.reset()[0], clone.reset()[0])


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("seed", range(4))
def test_set_state_replays_the_future(env_id, seed):
    env = gym.make(env_id).unwrapped
    env.reset(seed=seed)
    actions = rollout_actions(env, 120, seed=seed)
    for a in actions[:40]:
        env.step(a)
    state = env.get_state()
    future = [env.step(a) for a in actions[40:]]

    copy = gym.make(env_id).unwrapped
    copy.reset(seed=999)  # a different episode, then overwritten
    for restored in (env, copy):
        restored.set_state(state)
        for a, (obs, rew, term, trunc, info) in zip(actions[40:], future):
            o, r, te, tr, inf = restored.step(a)
            assert_obs_equal(obs, o, atol=1e-5)
            assert (r, te, tr, inf["is_success"]) == (rew, term, trunc, info["is_success"])


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_restored_copy_steps_independently(env_id):
    env = gym.make(env_id).unwrapped
    env.reset(seed=5)
    state = env.get_state()
    copy = gym.make(env_id).unwrapped
    copy.reset()
    copy.set_state(state)
    before = env.get_state()
    for a in rollout_actions(copy, 30, seed=1):
        copy.step(a)
    after = env.get_state()
    for k in before:
        np.testing.assert_array_equal(np.asarray(before[k]), np.asarray(after[k]), err_msg=k)
    # and the snapshot itself is not a view into the live env
    env.step(env.action_space.sample())
    np.testing.assert_array_equal(np.asarray(state["goal"]), np.asarray(before["goal"]))


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_state_from_another_configuration_is_rejected(env_id):
    env = gym.make(env_id, num_objects=3).unwrapped
    env.reset(seed=0)
    other = gym.make(env_id, num_objects=4).unwrapped
    other.reset(seed=0)
    with pytest.raises(ValueError, match="num_objects"):
        other.set_state(env.get_state())


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize(
    "bad",
    [np.zeros(2), np.zeros((1, 3)), np.zeros(5), [np.nan, 0, 0, 0], [np.inf, 0, 0, 0], "left", [1j, 0, 0, 0], [True, False, True, True]],
)
def test_malformed_actions_raise_value_error(env_id, bad):
    env = gym.make(env_id).unwrapped
    env.reset(seed=0)
    if isinstance(bad, list):
        bad = np.array(bad[: env.action_space.shape[0]])  # complex and bool arrays too: not real actions
    with pytest.raises(ValueError, match="action"):
        env.step(bad)


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("scale", ["1.0", True, None, float("nan")])
def test_object_scale_must_be_a_real_number(env_id, scale):
    with pytest.raises(ValueError, match="object_scale"):
        gym.make(env_id, object_scale=scale)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_out_of_range_actions_are_clipped(env_id):
    big, unit = (gym.make(env_id).unwrapped for _ in range(2))
    a = np.zeros(big.action_space.shape)
    a[0], a[1] = 7.0, -3.0
    for env in (big, unit):
        env.reset(seed=0)
    o_big, *_ = big.step(a)
    o_unit, *_ = unit.step(np.clip(a, -1, 1))
    assert_obs_equal(o_big, o_unit)


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize(
    "options, match",
    [
        ({"goal": (1, 1)}, "goal"),
        ({"goal": (0, 9)}, "goal"),
        ({"goal": (0.5, 1)}, "goal"),
        ({"goal": (0, 1, 2)}, "goal"),
        ({"colour": "red"}, "unknown"),
        ({"layout": {"objects": np.zeros((3, 2))}}, "objects"),
        ({"layout": {"objects": np.zeros((4, 5))}}, "objects"),
        ({"layout": {"agent": [np.nan, 0.0]}}, "agent"),
        ({"layout": {"agent": [50.0, 0.0]}}, "agent"),
        ({"layout": {"boxes": np.zeros((4, 2))}}, "layout"),
        ("goal", "options"),
    ],
)
def test_invalid_reset_options_raise_value_error(env_id, options, match):
    env = gym.make(env_id, num_objects=4).unwrapped
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options=options)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_overlapping_or_outside_layouts_are_rejected(env_id):
    env = gym.make(env_id, num_objects=2).unwrapped
    extra = [0.0] * (len(env.layout_columns) - 2)  # e.g. the angle
    with pytest.raises(ValueError, match="overlap"):
        env.reset(options={"layout": {"objects": np.array([[0.0, 0.0, *extra], [0.1, 0.1, *extra]])}})
    with pytest.raises(ValueError, match="inside the arena"):
        env.reset(options={"layout": {"objects": np.array([[0.0, 0.0, *extra], [100.0, 0.0, *extra]])}})


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_observation_positions_are_valid_layouts(env_id):
    """Observation coordinates and reset layouts share one unit, so a state can be re-posed."""
    env = gym.make(env_id).unwrapped
    obs, _ = env.reset(seed=11)
    for a in rollout_actions(env, 20, seed=2):
        a[-1] = -1.0  # nothing held, nothing stacked
        obs, *_ = env.step(a)
    o, ag = obs["objects"].astype(np.float64), obs["agent"].astype(np.float64)
    if "angle" in env.layout_columns:  # Magnetic Blocks: the angles from their cos and sin
        layout = {"objects": np.column_stack([o[:, 0], o[:, 1], np.arctan2(o[:, 3], o[:, 2])]), "agent": np.array([ag[0], ag[1], np.arctan2(ag[3], ag[2])])}
    else:  # Stacking Box: levels are not part of a layout, every box goes on the floor
        layout = {"objects": o[:, :2], "agent": ag[:2]}
    obs2, _ = env.reset(options={"goal": tuple(obs["goal"]), "layout": layout})
    np.testing.assert_allclose(obs2["objects"][:, :4], obs["objects"][:, :4], atol=1e-6)
    np.testing.assert_allclose(obs2["agent"][:2], obs["agent"][:2], atol=1e-6)
    np.testing.assert_array_equal(obs2["goal"], obs["goal"])


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("kwargs", [{"num_objects": 1}, {"num_objects": 9}, {"num_objects": 2.5}])
def test_bad_constructor_arguments(env_id, kwargs):
    with pytest.raises(ValueError, match="num_objects"):
        gym.make(env_id, **kwargs)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_goal_is_uniform_over_ordered_pairs(env_id):
    env = gym.make(env_id, num_objects=3).unwrapped
    counts = {}
    for seed in range(600):
        g = tuple(env.reset(seed=seed)[0]["goal"])
        counts[g] = counts.get(g, 0) + 1
    assert sorted(counts) == [(a, b) for a in range(3) for b in range(3) if a != b]
    assert min(counts.values()) > 600 / 6 * 0.7


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_rgb_array_rendering(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 5  # not a blank image
    for a in rollout_actions(env, 10, seed=0):
        env.step(a)
    assert not np.array_equal(frame, env.render())
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_rendering_without_pygame_says_what_to_install(env_id, monkeypatch):
    monkeypatch.setitem(sys.modules, "pygame", None)
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    with pytest.raises(DependencyNotInstalled, match="pygame-ce"):
        env.render()
