"""Scripted pilots: hand-written policies that perform each environment's goal interaction.

They are oracles for the tests (the rules can be carried out), sources of interaction data for the
tutorials, and a yardstick for learned skills. Each reads only the observation, like a policy.
"""

from __future__ import annotations

import numpy as np

from coil.envs import stacking_box


def _velocity_towards(delta: np.ndarray, max_step: float) -> np.ndarray:
    """A velocity action in [-1, 1]^2 that covers ``delta`` without overshooting."""
    dist = float(np.hypot(delta[0], delta[1]))
    if dist < 1e-9:
        return np.zeros(2)
    return delta / dist * min(1.0, dist / max_step)


def stacking_pilot(obs: dict[str, np.ndarray]) -> np.ndarray:
    """Stack A on B in ``coil/StackingBox-v0``: fly to A, grab it, carry it against B, let go.

    A box met on the way is stacked on and simply carried off again. Works for boxes on the floor
    and for A at the top of a stack.
    """
    objects, agent = obs["objects"], obs["agent"]
    a, b = (int(k) for k in obs["goal"])
    xy, z, held = objects[:, :2], objects[:, 2], np.flatnonzero(objects[:, 5] > 0.5)
    max_step = stacking_box.MAX_SPEED * stacking_box.DT
    a_on_b = z[a] == z[b] + 1 and np.allclose(xy[a], xy[b], atol=1e-4)
    if a_on_b:
        return np.array([0.0, 0.0, -1.0])
    if held.size and held[0] != a:
        return np.array([0.0, 0.0, -1.0])  # drop whatever else is held
    if not held.size:
        to_a = xy[a] - agent[:2]
        over_a = bool(np.max(np.abs(to_a)) < 0.5 * max_step)
        return np.array([*_velocity_towards(to_a, max_step), 1.0 if over_a else -1.0])
    return np.array([*_velocity_towards(xy[b] - xy[a], max_step), 1.0])


PILOTS = {"coil/StackingBox-v0": stacking_pilot}
"""The scripted pilot of each registered environment."""
