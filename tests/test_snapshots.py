"""Snapshots at the boundary: ``set_state`` accepts every state that play reaches, and a corrupted
one either raises ``ValueError`` naming the field (leaving the env as it was) or steps within the
observation space; nothing crashes or hangs. The reproductions come from a fuzz of the envs."""

from __future__ import annotations

import copy
import signal
import warnings
from contextlib import contextmanager

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import coil  # noqa: F401
from coil.envs import ENV_IDS
from coil.envs.pilots import pilot_for

ENV_IDS = ENV_IDS + ("coil/StackingBox-v0",)  # v0 stays registered for the records made with it
pytestmark = pytest.mark.filterwarnings("ignore:.*The environment coil/StackingBox-v0 is out of date:DeprecationWarning")


@contextmanager
def deadline(seconds: int):
    """Fail instead of hanging (a support cycle once made set_state loop forever)."""

    def expire(signum, frame):
        raise TimeoutError(f"took more than {seconds} s")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def played_states(env_id: str, steps: int = 400, seed: int = 0) -> tuple[gym.Env, list[dict]]:
    """Snapshots of noisy pilot play: states with held, stacked and connected objects among them."""
    env = gym.make(env_id, num_objects=4)
    pilot, rng = pilot_for(env), np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    states = []
    for _ in range(steps):
        action = np.clip(pilot(obs) + rng.normal(0.0, 0.3, env.action_space.shape), -1, 1).astype(np.float32)
        obs, _, terminated, truncated, _ = env.step(action)
        states.append(env.unwrapped.get_state())
        if terminated or truncated:
            obs, _ = env.reset()
    return env, states


with warnings.catch_warnings():  # made at import, outside the marks' reach
    warnings.filterwarnings("ignore", ".*The environment coil/StackingBox-v0 is out of date", DeprecationWarning)
    ENVS = {env_id: played_states(env_id) for env_id in ENV_IDS}


def same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(np.array_equal(np.asarray(a[k], dtype=object), np.asarray(b[k], dtype=object)) for k in a)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_every_state_that_play_reaches_is_accepted(env_id):
    env, states = ENVS[env_id]
    for state in states:
        env.unwrapped.set_state(state)
    assert any(s["held"] >= 0 for s in states)


REPRODUCTIONS = [
    ("coil/StackingBox-v1", "support", lambda s: np.array([0, -1, -1, -1])),  # a box on itself: looped forever
    ("coil/StackingBox-v1", "support", lambda s: np.array([1, 0, -1, -1])),  # a cycle: looped forever
    ("coil/StackingBox-v1", "support", lambda s: np.array([1, -1, 1, -1])),  # two boxes on one box
    ("coil/StackingBox-v1", "goal", lambda s: np.array([2, 2])),
    ("coil/StackingBox-v1", "goal", lambda s: np.array([0, 9])),
    ("coil/StackingBox-v1", "xy", lambda s: np.full_like(s["xy"], np.nan)),
    ("coil/StackingBox-v1", "xy", lambda s: s["xy"] + 10.0),
    ("coil/StackingBox-v1", "vel", lambda s: np.full_like(s["vel"], np.inf)),
    ("coil/StackingBox-v1", "held", lambda s: -5),
    ("coil/MagneticBlocks-v0", "held", lambda s: 2),  # a held index with no grab joint: segfaulted
    ("coil/MagneticBlocks-v0", "held", lambda s: 99),  # segfaulted too
    ("coil/MagneticBlocks-v0", "held", lambda s: -5),
    ("coil/MagneticBlocks-v0", "goal", lambda s: np.array([1, 1])),
    ("coil/MagneticBlocks-v0", "bodies", lambda s: s["bodies"][:3]),  # 3 of 5 rows
    ("coil/MagneticBlocks-v0", "bodies", lambda s: np.where(np.arange(6) == 0, np.nan, s["bodies"])),
    ("coil/MagneticBlocks-v0", "bodies", lambda s: s["bodies"] + [0, 0, 0, np.inf, 0, 0]),
    ("coil/MagneticBlocks-v0", "bodies", lambda s: s["bodies"] + [20.0, 0, 0, 0, 0, 0]),
    ("coil/MagneticBlocks-v0", "connected", lambda s: np.triu(np.ones((4, 4), dtype=bool), 1)),  # asymmetric
]


@pytest.mark.parametrize("env_id, field, corrupt", REPRODUCTIONS)
def test_a_corrupted_snapshot_raises_a_value_error_naming_the_field_and_leaves_the_env(env_id, field, corrupt):
    env, states = ENVS[env_id]
    env.unwrapped.set_state(states[50])
    before = env.unwrapped.get_state()
    bad = {**copy.deepcopy(states[10]), field: corrupt(states[10])}
    with deadline(5), pytest.raises(ValueError, match=f"state\\['{field}'\\]"):
        env.unwrapped.set_state(bad)
    assert same(env.unwrapped.get_state(), before)
    env.step(env.action_space.sample())  # and it still runs


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_missing_or_unknown_fields_are_named(env_id):
    env, states = ENVS[env_id]
    state = dict(states[0])
    field = "goal"
    del state[field]
    with pytest.raises(ValueError, match="missing fields \\['goal'\\]"):
        env.unwrapped.set_state(state)
    with pytest.raises(ValueError, match="unknown fields \\['colour'\\]"):
        env.unwrapped.set_state({**states[0], "colour": 1})


VALUES = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.integers(-20, 20),
    st.sampled_from([-1, 0, 1, 2, 3, 4, 1e9, -1e9]),
)


def mutations(state: dict) -> st.SearchStrategy:
    """A state with one field changed: an entry of an array set to any number, the field replaced
    by a number or by an array of another shape, or the field dropped."""
    fields = sorted(k for k in state if k not in ("num_objects", "object_scale"))

    def mutate(field, kind, value, index):
        new = copy.deepcopy(state)
        old = np.asarray(state[field]) if not isinstance(state[field], (list, tuple)) or not state[field] or not isinstance(state[field][0], tuple) else None
        if kind == "entry" and old is not None and old.size:
            arr = old.astype(np.float64).copy()
            arr.flat[index % arr.size] = value
            new[field] = arr
        elif kind == "scalar":
            new[field] = value
        elif kind == "shape" and old is not None:
            new[field] = np.zeros(old.shape + (2,)) if old.ndim < 3 else np.zeros(2)
        elif kind == "drop":
            del new[field]
        elif field == "joints" and state[field]:
            joint = list(state[field][index % len(state[field])])
            joint[index % 5] = value
            new[field] = [tuple(joint)] + list(state[field][1:])
        return new

    return st.builds(mutate, st.sampled_from(fields), st.sampled_from(["entry", "scalar", "shape", "drop", "joint"]), VALUES, st.integers(0, 1000))


@pytest.mark.parametrize("env_id", ENV_IDS)
# derandomized, so that CI replays the same 150 examples; a wider search once in a while:
# sed 's/max_examples=150, derandomize=True/max_examples=4000/' this file, run it with --hypothesis-seed=N
@settings(max_examples=150, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.data())
def test_a_mutated_snapshot_is_refused_or_steps_within_the_observation_space(env_id, data):
    env, states = ENVS[env_id]
    state = states[data.draw(st.integers(0, len(states) - 1))]
    bad = data.draw(mutations(state))
    with deadline(10):
        try:
            env.unwrapped.set_state(bad)
        except ValueError:
            return
        for _ in range(3):
            obs, *_ = env.step(env.action_space.sample())
            assert env.observation_space.contains(obs), obs
