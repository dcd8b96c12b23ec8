"""What coil's object-centric environments share: argument checks, the spaces, ``reset`` with its
options, the goal pair (A, B), pickling through ``get_state`` / ``set_state``, and rendering."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from coil.envs import rendering, validation

RENDER_SIZE = 480  # pixels per side of a rendered frame
MIN_OBJECT_SCALE, MAX_OBJECT_SCALE = 0.25, 1.5  # object sizes allowed, relative to each env's default


class ObjectEnv(gym.Env):
    """Base class: a subclass implements ``_build_world`` (a fresh Box2D world), ``_random_layout``,
    ``_check_layout`` and ``_place`` (the objects and agent of a ``reset`` layout), ``_observation``,
    ``_info``, ``_is_success``, ``get_state``, ``set_state``, ``intervene`` and ``_draw``."""

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 10}
    arena_half: float
    agent_radius: float
    init_args: tuple[str, ...]  # the constructor arguments (but the render mode) that rebuild an equal env
    layout_columns: tuple[str, ...]  # the columns of reset(options={"layout": {"objects": ...}})
    agent_columns: tuple[str, ...] = ("x", "y")  # those of layout["agent"]: x, y, then maybe more (an angle)
    object_columns: tuple[str, ...]  # the columns of an observation's "objects" rows
    agent_observation_columns: tuple[str, ...]  # the columns of an observation's "agent" row

    def _check_common(self, num_objects, object_scale, render_mode, half: float) -> None:
        """The arguments every env takes; ``half`` is an object's half side at ``object_scale`` 1."""
        if not isinstance(num_objects, (int, np.integer)) or not 2 <= num_objects <= 8:
            raise ValueError(f"num_objects must be an integer from 2 to 8, got {num_objects!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.num_objects = int(num_objects)
        self.render_mode = render_mode
        self.object_scale = validation.check_real("object_scale", object_scale, MIN_OBJECT_SCALE, MAX_OBJECT_SCALE)
        self.half = half * self.object_scale
        self._world = None
        self._canvas = None

    def _make_spaces(self, objects: tuple[list, list], agent: tuple[list, list], action_dim: int) -> None:
        """Observations of one row per object and one for the agent, each within its (low, high),
        and the goal pair; actions of ``action_dim`` values in [-1, 1]."""
        n = self.num_objects
        objects = spaces.Box(*(np.tile(np.array(bound, dtype=np.float32), (n, 1)) for bound in objects), dtype=np.float32)  # (N, D)
        agent = spaces.Box(*(np.array(bound, dtype=np.float32) for bound in agent), dtype=np.float32)
        self.observation_space = spaces.Dict({"objects": objects, "agent": agent, "goal": spaces.MultiDiscrete([n, n])})
        self.action_space = spaces.Box(-1.0, 1.0, (action_dim,), dtype=np.float32)

    def _arguments(self) -> dict[str, Any]:
        """The constructor arguments but the render mode: what a snapshot must be taken with."""
        return {name: getattr(self, name) for name in self.init_args}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        goal, layout = validation.check_reset_options(options, self.num_objects, self.layout_columns, self.agent_columns)
        objects, agent = (layout.get("objects"), layout.get("agent")) if layout else (None, None)
        rng = self.np_random
        if goal is None:  # a uniformly random ordered pair of distinct objects
            goal = rng.choice(self.num_objects, size=2, replace=False)
        if objects is None:
            objects = self._random_layout(rng)
        else:
            self._check_layout(objects)
        if agent is None:
            agent = self._random_agent(rng, objects)
        else:
            self._check_agent(agent, objects)
        self._build_world()
        self._set_goal(goal)
        self._place(objects, agent)
        if self.render_mode == "human":
            self.render()
        return self._observation(), self._info(self._is_success())

    def _scatter(self, rng: np.random.Generator, lim: float, min_gap: float, norm: Callable[[float, float], float], what: str) -> np.ndarray:
        """(N, 2) positions drawn uniformly in [-lim, lim]^2, every two at least ``min_gap`` apart by
        ``norm(dx, dy)``: rejection sampling that starts over after 2000 draws, 100 times at most."""
        for _ in range(100):
            xy = []
            for _ in range(2000):
                p = rng.uniform(-lim, lim, size=2)
                if all(norm(p[0] - q[0], p[1] - q[1]) >= min_gap for q in xy):
                    xy.append(p)
                    if len(xy) == self.num_objects:
                        return np.array(xy)
        raise RuntimeError(f"could not place the {what} without overlap; lower object_scale")

    def _random_agent(self, rng: np.random.Generator, objects: np.ndarray) -> np.ndarray:
        lim = self.arena_half - self.agent_radius
        return rng.uniform(-lim, lim, size=2)

    def _check_agent(self, agent: np.ndarray, objects: np.ndarray) -> None:
        if np.any(np.abs(agent[:2]) > self.arena_half - self.agent_radius):
            raise ValueError(f"layout 'agent' must lie within +-{self.arena_half - self.agent_radius} world units")

    def _set_goal(self, goal) -> None:
        self._goal = np.array(goal, dtype=np.int64)
        self._goal_a, self._goal_b = int(goal[0]), int(goal[1])

    def _check_snapshot(self, state: dict[str, Any], keys: tuple[str, ...]) -> None:
        """A snapshot has exactly the fields ``keys`` and was taken from an env with these arguments."""
        validation.check_state_keys(state, keys)
        mine = self._arguments()
        theirs = {k: state.get(k) for k in mine}
        if theirs != mine:
            raise ValueError(f"state was taken from an env with {theirs}; this env has {mine}")

    def __getstate__(self):
        return {
            "kwargs": {**self._arguments(), "render_mode": self.render_mode},
            "sim": self.get_state() if self._world is not None else None,
            "np_random": self._np_random.bit_generator.state if self._np_random is not None else None,
        }

    def __setstate__(self, saved):
        self.__init__(**saved["kwargs"])
        if saved["np_random"] is not None:
            rng = np.random.Generator(getattr(np.random, saved["np_random"]["bit_generator"])())
            rng.bit_generator.state = saved["np_random"]
            self._np_random = rng
        if saved["sim"] is not None:
            self.set_state(saved["sim"])

    def render(self):
        if self.render_mode is None:
            gym.logger.warn('render() was called without a render_mode; make the env with render_mode="rgb_array"')
            return None
        if self._world is None:
            raise RuntimeError("call reset() before render()")
        if self._canvas is None:
            self._canvas = rendering.Canvas(self.arena_half, RENDER_SIZE, self.render_mode)
        self._canvas.clear()
        self._draw(self._canvas)
        return self._canvas.show(self.metadata["render_fps"])

    def close(self):
        if self._canvas is not None:
            self._canvas.close()
            self._canvas = None
