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
        try:
            arr = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise ValueError(f"action must be {len(columns)} numbers ({', '.join(columns)}), got {action!r}") from err
    if arr.shape != (len(columns),):
        raise ValueError(f"action must have shape ({len(columns)},) ({', '.join(columns)}), got shape {arr.shape}")
    values = arr.tolist()
    if not all(map(math.isfinite, values)):
        raise ValueError(f"action must be finite, got {values}")
    values[:-1] = [min(1.0, max(-1.0, v)) for v in values[:-1]]
    return values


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
                raise ValueError(
                    f"layout 'objects' must be a finite ({n}, {len(layout_columns)}) array of {cols}, "
                    f"got shape {obj.shape}"
                )
            layout["objects"] = obj
        if layout.get("agent") is not None:
            ag = np.asarray(layout["agent"], dtype=np.float64)
            if ag.ndim != 1 or not 2 <= len(ag) <= len(agent_columns) or not np.all(np.isfinite(ag)):
                allowed = " or ".join(f"({k},) {', '.join(agent_columns[:k])}" for k in range(2, len(agent_columns) + 1))
                raise ValueError(f"layout 'agent' must be a finite array: {allowed}; got shape {ag.shape}")
            layout["agent"] = ag
    return goal, layout
