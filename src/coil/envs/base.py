"""What coil's object-centric environments share: argument checks, the goal pair (A, B), pickling
through ``get_state`` / ``set_state``, and the rendering entry point."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from coil.envs import rendering

RENDER_SIZE = 480  # pixels per side of a rendered frame


class ObjectEnv(gym.Env):
    """Base class: a subclass builds its Box2D world in ``reset`` and implements ``get_state``,
    ``set_state``, ``_init_kwargs`` and ``_draw``."""

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 10}
    arena_half: float
    layout_columns: tuple[str, ...]  # the columns of reset(options={"layout": {"objects": ...}})
    object_columns: tuple[str, ...]  # the columns of an observation's "objects" rows

    def _check_common(self, num_objects, render_mode) -> None:
        if not isinstance(num_objects, (int, np.integer)) or not 2 <= num_objects <= 8:
            raise ValueError(f"num_objects must be an integer from 2 to 8, got {num_objects!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.num_objects = int(num_objects)
        self.render_mode = render_mode
        self._world = None
        self._canvas = None

    def _init_kwargs(self) -> dict[str, Any]:
        """The constructor arguments that rebuild an equal env (for pickling)."""
        raise NotImplementedError

    def get_state(self) -> dict[str, Any]:
        raise NotImplementedError

    def set_state(self, state: dict[str, Any]) -> None:
        raise NotImplementedError

    def _draw(self, canvas: rendering.Canvas) -> None:
        raise NotImplementedError

    def intervene(self, state: dict[str, Any], index: int, row) -> dict[str, Any]:
        """A copy of snapshot ``state`` with object ``index`` set to observation row ``row``."""
        raise NotImplementedError

    def layout_from_obs(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The ``reset(options={"layout": ...})`` that puts the objects and agent where ``obs``
        shows them: observations and layouts share one unit, the world unit."""
        raise NotImplementedError

    def _set_goal(self, goal) -> None:
        self._goal = np.array(goal, dtype=np.int64)
        self._goal_a, self._goal_b = int(goal[0]), int(goal[1])

    def _draw_goal(self, rng: np.random.Generator) -> tuple[int, int]:
        """A uniformly random ordered pair of distinct objects."""
        a, b = rng.choice(self.num_objects, size=2, replace=False)
        return int(a), int(b)

    def _check_same_configuration(self, state: dict[str, Any]) -> None:
        mine = self._init_kwargs()
        theirs = {k: state.get(k) for k in mine if k != "render_mode"}
        if any(theirs[k] != mine[k] for k in theirs):
            raise ValueError(
                f"state was taken from an env with {theirs}; this env has "
                f"{ {k: mine[k] for k in theirs} }"
            )

    def __getstate__(self):
        return {
            "kwargs": self._init_kwargs(),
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
