"""Scripted pilots: hand-written policies that perform each environment's goal interaction.

They are oracles for the tests (the rules can be carried out), sources of interaction data for the
tutorials, and a yardstick for learned skills. Each reads only the observation, like a policy.
"""

from __future__ import annotations

import functools
import math
from typing import Callable

import numpy as np

from coil.envs import magnetic_blocks, stacking_box


def _velocity_towards(delta: np.ndarray, max_step: float) -> np.ndarray:
    """A velocity action in [-1, 1]^2 that covers ``delta`` without overshooting."""
    dist = float(np.hypot(delta[0], delta[1]))
    if dist < 1e-9:
        return np.zeros(2)
    return delta / dist * min(1.0, dist / max_step)


def stacking_pilot(obs: dict[str, np.ndarray]) -> np.ndarray:
    """Stack A on B in ``coil/StackingBox-v1``: fly to A, grab it, carry it against B, let go.

    A box met on the way is stacked on and simply carried off again. Works for boxes on the floor
    and for A at the top of a stack.
    """
    objects, agent = obs["objects"], obs["agent"]
    a, b = (int(k) for k in obs["goal"])
    xy, z, held = objects[:, :2], objects[:, 2], np.flatnonzero(objects[:, 5] > 0.5)
    max_step = stacking_box.MAX_SPEED * stacking_box.DT
    a_on_b = z[a] == z[b] + 1 and np.allclose(xy[a], xy[b], atol=1e-4)
    if a_on_b or (held.size and held[0] != a):
        return np.array([0.0, 0.0, -1.0])  # done, or drop whatever else is held
    if not held.size:
        to_a = xy[a] - agent[:2]
        over_a = bool(np.max(np.abs(to_a)) < 0.5 * max_step)
        return np.array([*_velocity_towards(to_a, max_step), 1.0 if over_a else -1.0])
    return np.array([*_velocity_towards(xy[b] - xy[a], max_step), 1.0])


KP_TURN, KD_TURN = 8.0, 1.5
# position gains in action units, for the reference force of 2.5: stronger agents need less
KP_MOVE, KD_MOVE = 3.0, 1.5
GAIN = 2.5 / magnetic_blocks.MAX_FORCE


def _quarter_turn(angle: float) -> float:
    """``angle`` folded into [-pi/4, pi/4]: how far a square is from lining up, either way."""
    return angle - (math.pi / 2) * round(angle / (math.pi / 2))


def _pd(error: np.ndarray, velocity: np.ndarray, kp: float, kd: float) -> np.ndarray:
    return np.clip(kp * error - kd * velocity, -1.0, 1.0)


def magnetic_pilot(obs: dict[str, np.ndarray], half: float = magnetic_blocks.BLOCK_HALF) -> np.ndarray:
    """Connect A to B in ``coil/MagneticBlocks-v0``: grab A on its side away from B, turn it
    parallel to B, carry it flush against B's nearest face. ``half`` is the blocks' half side
    (``env.unwrapped.half``); it is not part of the observation.

    Blocks in the way are not avoided, so A may connect to another block first: the pilot then
    fails that episode, as a careless learner would.
    """
    objects, agent = obs["objects"], obs["agent"]
    a, b = (int(k) for k in obs["goal"])
    pos, vel, omega = agent[:2], agent[4:6], float(agent[6])
    ca, cb = objects[a, :2], objects[b, :2]
    angle_a = math.atan2(objects[a, 3], objects[a, 2])
    angle_b = math.atan2(objects[b, 3], objects[b, 2])
    held = np.flatnonzero(objects[:, 7] > 0.5)
    radius = magnetic_blocks.AGENT_RADIUS

    # B's face that looks at A, as a unit normal
    k = angle_b + (math.pi / 2) * round((math.atan2(*(ca - cb)[::-1]) - angle_b) / (math.pi / 2))
    normal = np.array([math.cos(k), math.sin(k)])

    if held.size and held[0] != a:
        return np.array([0.0, 0.0, 0.0, -1.0])
    if not held.size:
        # stand on A's far side from B, touching it, and grab
        away = (ca - cb) / max(np.linalg.norm(ca - cb), 1e-9)
        rel = math.atan2(away[1], away[0]) - angle_a
        to_rim = half / max(abs(math.cos(rel)), abs(math.sin(rel)))
        target = ca + away * (to_rim + radius + 0.02)
        if np.linalg.norm(pos - ca) < to_rim + radius + 0.5 * half and np.dot(pos - ca, away) < 0.0:
            # on the wrong side of A: go around it, sideways first
            side = np.array([-away[1], away[0]])
            side *= np.sign(np.dot(pos - ca, side)) or 1.0
            target = ca + side * (half * 1.5 + radius + 0.1)
        error = target - pos
        rim = np.linalg.norm(pos - ca) - to_rim - radius
        behind = np.dot(pos - ca, away) > 0.8 * np.linalg.norm(pos - ca)  # within ~35 degrees
        grab = 1.0 if behind and rim < magnetic_blocks.GRAB_REACH else -1.0
        return np.array([*_pd(error, vel, KP_MOVE * GAIN, KD_MOVE * GAIN), -0.3 * omega, grab])

    # holding A: turn it parallel to B, then bring its centre to a block's width from B's face.
    # Pushing a held block from behind is unstable (it swings round to trail the agent), so the
    # torque also holds the agent's heading: the grab geometry stays as it was.
    turn = _quarter_turn(angle_b - angle_a)
    torque = float(np.clip(KP_TURN * turn - KD_TURN * omega, -1.0, 1.0))
    stand_off = 0.0 if abs(turn) < math.radians(4.0) else 0.4
    target_a = cb + normal * (2 * half + 0.01 + stand_off)
    force = _pd(target_a - ca, vel, KP_MOVE * GAIN, KD_MOVE * GAIN) * (1.0 if abs(turn) < math.radians(15.0) else 0.4)
    return np.array([*force, torque, 1.0])


PILOTS = {"coil/StackingBox-v1": stacking_pilot, "coil/StackingBox-v0": stacking_pilot, "coil/MagneticBlocks-v0": magnetic_pilot}
"""The scripted pilot of each registered environment."""


def pilot_for(env) -> Callable[[dict[str, np.ndarray]], np.ndarray]:
    """The scripted pilot of a (possibly wrapped) coil env, as a function of the observation."""
    unwrapped = env.unwrapped
    if isinstance(unwrapped, magnetic_blocks.MagneticBlocksEnv):
        return functools.partial(magnetic_pilot, half=unwrapped.half)
    if isinstance(unwrapped, stacking_box.StackingBoxEnv):
        return stacking_pilot
    raise ValueError(f"no scripted pilot for {type(unwrapped).__name__}; pilots exist for {sorted(PILOTS)}")
