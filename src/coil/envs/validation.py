"""Checks at the environments' boundary (``step`` and ``reset``), with messages that say what is allowed."""

from __future__ import annotations

import math

import numpy as np


def check_action(action, columns: tuple[str, ...]) -> list[float]:
    """The action as Python floats, the first columns clipped to [-1, 1] (the last, grab, is a sign).

    Raises ValueError for a wrong shape, a non-numeric value, NaN or inf.
    """
    if isinstance(action, np.ndarray) and action.dtype.kind == "f":
        arr = action  # the usual case: no conversion needed
    else:
        arr = np.asarray(action)
        if arr.dtype.kind not in "iuf":  # complex, bool, strings, objects
            raise ValueError(f"action must be {len(columns)} real numbers ({', '.join(columns)}), got {action!r}")
    if arr.shape != (len(columns),):
        raise ValueError(f"action must have shape ({len(columns)},) ({', '.join(columns)}), got shape {arr.shape}")
    values = arr.tolist()
    if not all(map(math.isfinite, values)):
        raise ValueError(f"action must be finite, got {values}")
    values[:-1] = [min(1.0, max(-1.0, v)) for v in values[:-1]]
    return values


def check_real(name: str, value, low: float, high: float) -> float:
    """A constructor argument: a real number (not a bool or a string) in [low, high]."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)) or not low <= value <= high:
        raise ValueError(f"{name} must be a number in [{low}, {high}], got {value!r}")
    return float(value)


def check_reset_options(options, n: int, layout_columns: tuple[str, ...], agent_columns: tuple[str, ...] = ("x", "y")):
    """Validate ``reset(options=...)``; return (goal as a tuple or None, layout dict or None).

    ``layout_columns`` names the columns of ``layout["objects"]`` (an (n, len(columns)) array);
    ``layout["agent"]`` holds the first two or more of ``agent_columns`` (x, y, then e.g. an angle).
    """
    if options is None:
        return None, None
    if not isinstance(options, dict):
        raise ValueError(f"options must be a dict with keys 'goal' and/or 'layout', got {type(options).__name__}")
    unknown = set(options) - {"goal", "layout"}
    if unknown:
        raise ValueError(f"unknown reset options {sorted(unknown)}; allowed: 'goal', 'layout'")
    goal = options.get("goal")
    if goal is not None:
        g = np.asarray(goal)
        if g.shape != (2,) or g.dtype.kind not in "iu" or not (0 <= g.min() and g.max() < n) or g[0] == g[1]:
            raise ValueError(f"options['goal'] must be two different object indices in [0, {n}), got {goal!r}")
        goal = (int(g[0]), int(g[1]))
    layout = options.get("layout")
    if layout is not None:
        cols = ", ".join(layout_columns)
        if not isinstance(layout, dict) or set(layout) - {"objects", "agent"}:
            raise ValueError(
                f"options['layout'] must be a dict with keys 'objects' ((N, {len(layout_columns)}): {cols}) "
                f"and/or 'agent' ({', '.join(agent_columns)})"
            )
        layout = dict(layout)
        if layout.get("objects") is not None:
            obj = np.asarray(layout["objects"], dtype=np.float64)
            if obj.shape != (n, len(layout_columns)) or not np.all(np.isfinite(obj)):
                raise ValueError(f"layout 'objects' must be a finite ({n}, {len(layout_columns)}) array of {cols}, got shape {obj.shape}")
            layout["objects"] = obj
        if layout.get("agent") is not None:
            ag = np.asarray(layout["agent"], dtype=np.float64)
            if ag.ndim != 1 or not 2 <= len(ag) <= len(agent_columns) or not np.all(np.isfinite(ag)):
                allowed = " or ".join(f"({k},) {', '.join(agent_columns[:k])}" for k in range(2, len(agent_columns) + 1))
                raise ValueError(f"layout 'agent' must be a finite array: {allowed}; got shape {ag.shape}")
            layout["agent"] = ag
    return goal, layout


def check_state_keys(state, keys: tuple[str, ...]) -> None:
    """A snapshot must be a dict with exactly the fields ``get_state`` writes."""
    if not isinstance(state, dict):
        raise ValueError(f"state must be a dict from get_state(), got {type(state).__name__}")
    missing, unknown = sorted(set(keys) - set(state)), sorted(set(state) - set(keys))
    if missing or unknown:
        raise ValueError(f"state has missing fields {missing} and unknown fields {unknown}; get_state() writes {list(keys)}")


def state_array(state: dict, key: str, shape: tuple[int | None, ...], bound: float | np.ndarray | None = None, integer: bool = False) -> np.ndarray:
    """``state[key]`` as a float64 (or int64) array of ``shape`` (None: any length), finite and,
    with ``bound``, within [-bound, bound] (elementwise where ``bound`` is an array)."""
    try:
        value = np.array(state[key], dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"state[{key!r}] must be numbers of shape {shape}, got {state[key]!r}") from err
    if value.ndim != len(shape) or any(want is not None and got != want for got, want in zip(value.shape, shape)):
        raise ValueError(f"state[{key!r}] must have shape {shape}, got {value.shape}")
    if not np.all(np.isfinite(value)):
        raise ValueError(f"state[{key!r}] must be finite, got {value.tolist()}")
    if bound is not None and np.any(np.abs(value) > bound):
        where = tuple(int(i) for i in np.argwhere(np.abs(value) > bound)[0])
        limit = float(np.broadcast_to(bound, value.shape)[where])
        raise ValueError(f"state[{key!r}]{list(where)} is {value[where]:.6g}, outside [-{limit:.6g}, {limit:.6g}]")
    if integer:
        if np.any(value != np.round(value)):
            raise ValueError(f"state[{key!r}] must hold integers, got {value.tolist()}")
        return value.astype(np.int64)
    return value


def state_index(state: dict, key: str, n: int) -> int:
    """``state[key]`` as an object index in [-1, n), -1 meaning none."""
    value = state[key]
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or not -1 <= value < n:
        raise ValueError(f"state[{key!r}] must be an integer from -1 (none) to {n - 1}, got {value!r}")
    return int(value)


def state_goal(state: dict, n: int) -> np.ndarray:
    """``state["goal"]``: two different object indices in [0, n)."""
    goal = state_array(state, "goal", (2,), n, integer=True)
    if goal.min() < 0 or goal.max() >= n or goal[0] == goal[1]:
        raise ValueError(f"state['goal'] must be two different object indices in [0, {n}), got {goal.tolist()}")
    return goal
