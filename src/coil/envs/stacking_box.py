"""Stacking Box: the 2.5-D stacking environment of COIL (AAAI-24), section "Experiments / Environments".

A cursor moves over a walled floor of equal square boxes; it grabs a box, and a held box moved
against another box lands on top of that box's stack in the same transition. Heights are integer
levels, the interaction the paper's goal (A, B) asks for is "A rests directly on B".
"""

from __future__ import annotations

from typing import Any

import numpy as np

from coil.envs import physics, rendering, validation
from coil.envs.base import ObjectEnv

ARENA_HALF = 3.0  # the floor is [-3, 3]^2 world units
BOX_HALF = 0.35  # half side of a box at object_scale 1.0
AGENT_RADIUS = 0.1  # the cursor's body: it grabs what it overlaps (v1) and stops at the walls; it passes over boxes
MAX_SPEED = 2.0  # cursor speed at |action| = 1, world units per second
FPS = 10
DT = 1.0 / FPS
FLOOR_DAMPING = 4.0  # linear damping of boxes sliding on the floor, 1/s
BOX_DENSITY = 1.0
BOX_MASK = physics.CATEGORY_WALL | physics.CATEGORY_OBJECT  # what a box on the floor collides with
# Footprints must overlap by more than this (in x and in y) to count as overlapping: boxes resting
# against each other sit about 0.015 apart, and a sliding one may sink a few thousandths in.
OVERLAP_TOLERANCE = 0.02
LAYOUT_MARGIN = 0.05  # extra clearance between boxes placed at reset
OBJECT_COLUMNS = ("x", "y", "z", "vx", "vy", "held")
AGENT_COLUMNS = ("x", "y", "holding")
ACTION_COLUMNS = ("vx", "vy", "grab")
LAYOUT_COLUMNS = ("x", "y")
LABELS = ("No-Event", "Grab-A", "Grab-B", "Place-AB", "Stack-AB", "Stack-AX", "Stack-XB")
STATE_KEYS = ("num_objects", "object_scale", "goal", "xy", "vel", "support", "held", "held_offset", "touching", "agent_xy", "agent_vel")
WALL_SLACK = 0.05  # how far a snapshot's footprint may reach into a wall (Box2D's skin lets it 0.01-0.02)


def footprint_gap(offset, half: float):
    """Distance from a point at ``offset`` (..., 2) from a box's centre to that box's square
    footprint of half side ``half``: 0 on or inside it."""
    return np.hypot(*np.moveaxis(np.maximum(np.abs(offset) - half, 0.0), -1, 0))


class StackingBoxEnv(ObjectEnv):
    """
    ## Description
    A top-down square arena ``[-3, 3]^2`` (world units) holds ``num_objects`` equal square boxes
    and a cursor. The cursor flies over the boxes (it never collides with them) and can grab the
    topmost box that its disc (radius 0.1) overlaps. A held box is lifted and moves with the
    cursor; when it is moved against another box it is placed on top of that box's stack, within
    the same transition, and let go.
    Box heights are integer levels (0 on the floor). Boxes on the floor are Box2D bodies that
    collide with each other and the walls; a box released on the floor keeps the cursor's
    velocity and slides (damped), so it can push other boxes; a stack moves with its bottom box.
    Each episode draws a goal ``(A, B)``: the interaction to make is "A rests directly on B".

    ## Action Space
    ``Box(-1, 1, (3,), float32)``:

    | index | meaning |
    |---|---|
    | 0, 1 | cursor velocity in x and y, times ``MAX_SPEED`` (2 world units per second) |
    | 2 | grab: a box is held while this is > 0 and released when it is <= 0 |

    Values outside [-1, 1] are clipped. An action of the wrong shape, or with NaN or inf,
    raises ``ValueError``.

    ## Rules, in the order they apply within a step
    1. **Release.** If grab <= 0 a held box is let go. If it still overlaps the box it rested on
       when grabbed, it settles back on that box's top (snapped to its x, y); otherwise it lands on
       the floor with the cursor's velocity.
    2. **Grab.** If grab > 0 and nothing is held, the topmost box that the cursor's disc
       (radius 0.1) overlaps becomes held; of several at the same level, the one whose centre is
       nearest by max(|dx|, |dy|) (nothing happens if there is none). A grabbed box keeps
       resting on its support until it is moved off it.
    3. **Physics.** The cursor moves at the commanded velocity (stopped by the walls); the world
       steps by ``1 / FPS`` seconds; the held box follows the cursor at the offset it was grabbed
       with, and a cursor that carries a box stops where the box meets a wall (both then report
       the velocity of the motion that happened); every stacked box takes the x, y of its support.
    4. **Falling.** A box whose support has moved away from under it (footprints no longer
       overlap) falls to the level below: a held box slid off its support is carried at level 0.
    5. **Stacking.** If the held box now overlaps a box it did not overlap before the step, it is
       placed on top of that box's stack (the one with the largest overlap if several), snapped
       to its x, y, and let go. With grab still > 0 it may be grabbed again on the next step,
       which leaves it resting where it is until it is moved off.

    ## Observation Space
    ``Dict`` with

    - ``"objects"``: float32 ``(N, 6)``, one row per box: ``x``, ``y`` (world units, the box
      centre), ``z`` (stack level: 0 on the floor, 1 on top of one box, ...), ``vx``, ``vy`` (world
      units per second; a stacked box reports its stack's velocity, a held one the cursor's),
      ``held`` (1.0 for the held box, else 0.0).
    - ``"agent"``: float32 ``(3,)``: cursor ``x``, ``y`` and ``holding`` (1.0 while a box is held).
    - ``"goal"``: ``MultiDiscrete([N, N])``, the pair ``(A, B)``, ``A != B``.

    ## Rewards
    1.0 on every step at which A rests directly on B (the paper's sparse ground truth, Sparse-GT),
    else 0.0.

    ## Starting State
    Boxes on the floor at uniformly random, non-overlapping positions; the cursor at a uniformly
    random position; the goal drawn uniformly among ordered pairs of distinct boxes.
    ``reset(options={"goal": (A, B), "layout": {"objects": (N, 2) xy, "agent": (2,) xy}})`` fixes
    either or both.

    ## Episode End
    No termination. Truncation after ``max_episode_steps`` (100 when made with ``gym.make``).

    ## Info
    ``"is_success"`` (A rests directly on B), ``"support"`` (int64 ``(N,)``: the box each box rests
    on, -1 for the floor), ``"held"`` (index of the held box, or -1), and ``"labels"``: state labels
    relative to the goal (A, B) in the style of the paper's Magnetic Blocks analysis (Table 1), as
    booleans (several can hold at once), for ``coil analyze``:

    | label | holds when |
    |---|---|
    | ``Grab-A`` | the cursor holds A |
    | ``Grab-B`` | the cursor holds B |
    | ``Place-AB`` | A came to rest directly on B at this step (the interaction's onset) |
    | ``Stack-AB`` | A rests directly on B (``is_success``) |
    | ``Stack-AX`` | A rests directly on a box other than B |
    | ``Stack-XB`` | a box other than A rests directly on B |
    | ``No-Event`` | none of the six above |

    ## Arguments
    ``num_objects`` (2 to 8, default 4), ``object_scale`` (scale of the box side, default 1.0, in
    [0.25, 1.5]), ``render_mode`` (``"rgb_array"`` or ``"human"``).

    ## Version History
    - v1: the cursor grabs a box that its disc overlaps, as the paper has it ("can grab an object
      that overlaps with the agent"); the disc is the cursor's body, of the radius that already
      stopped it at the walls, and is drawn at that size (v0 drew it 1.5 times larger; its class
      now draws the same disc).
    - v0: the cursor grabbed only a box whose footprint contained its centre, a point, while it
      was drawn as a disc. Kept (``StackingBoxV0Env``) so that results recorded with it rerun.

    ## Replay
    ``env.unwrapped.get_state()`` returns a snapshot and ``set_state(state)`` restores it, on this
    env or on another one of the same version made with the same arguments: stepping from the
    restored state repeats the original's observations, bit for bit. (Until 2026-12-21 a lifted
    box's body was switched off, which gave it a new broad-phase id when it landed; an env restored
    into many times then ordered the contacts of boxes pressed together unlike the live one, and a
    fuzz of 100,000 steps found one replay 0.005 off. The rules are unchanged.)
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": FPS}
    grab_radius = AGENT_RADIUS  # how far from the cursor's centre a box can be grabbed
    LABELS = LABELS  # the names of info["labels"]
    arena_half, agent_radius = ARENA_HALF, AGENT_RADIUS
    init_args = ("num_objects", "object_scale")
    layout_columns, object_columns, agent_observation_columns = LAYOUT_COLUMNS, OBJECT_COLUMNS, AGENT_COLUMNS

    def __init__(self, num_objects: int = 4, object_scale: float = 1.0, render_mode: str | None = None):
        self._check_common(num_objects, object_scale, render_mode, BOX_HALF)
        # Nothing moves faster than the cursor's diagonal speed: collisions are inelastic.
        a, v, top = ARENA_HALF, 2.0 * MAX_SPEED, self.num_objects - 1
        self._make_spaces(objects=([-a, -a, 0, -v, -v, 0], [a, a, top, v, v, 1]), agent=([-a, -a, 0], [a, a, 1]), action_dim=3)

    def _build_world(self) -> None:
        """A fresh world each episode, so that an episode never depends on the previous one."""
        self._world = world = physics.make_world(ARENA_HALF)
        self._boxes = []
        for _ in range(self.num_objects):
            # bullet: continuous collision between boxes, so a box thrown at 0.3 units per step
            # stops at the other's face instead of sinking into it for a step
            body = world.CreateDynamicBody(position=(0.0, 0.0), fixedRotation=True, allowSleep=False, linearDamping=FLOOR_DAMPING, bullet=True)
            body.CreatePolygonFixture(
                box=(self.half, self.half), density=BOX_DENSITY, friction=0.3, categoryBits=physics.CATEGORY_OBJECT, maskBits=BOX_MASK
            )
            self._boxes.append(body)
        self._agent = world.CreateDynamicBody(position=(0.0, 0.0), fixedRotation=True, allowSleep=False)
        self._agent.CreateCircleFixture(radius=AGENT_RADIUS, density=1.0, categoryBits=physics.CATEGORY_AGENT, maskBits=physics.CATEGORY_WALL)
        self._bodies = [*self._boxes, self._agent]
        n = self.num_objects
        # One row per box, the observation's columns in float64. Floor boxes are read back from
        # Box2D after every step; for lifted boxes (held or stacked) these rows are the truth.
        self._objects = np.zeros((n, len(OBJECT_COLUMNS)))
        self._xy = self._objects[:, 0:2]  # views into _objects
        self._vel = self._objects[:, 3:5]
        self._support = np.full(n, -1, dtype=np.int64)
        # Derived by _restack() whenever a support or the held box changes, for the hot loop:
        self._rows = [self._objects[i] for i in range(n)]  # row views
        self._floor: list[tuple[np.ndarray, object]] = []  # (row, body) of each simulated box
        self._stacked: list[tuple[int, int]] = []  # (box, support), bottom-up
        self._held = -1
        self._held_offset = (0.0, 0.0)
        self._touching: frozenset[int] = frozenset()  # boxes the held box overlapped after the last step
        self._agent_xy = (0.0, 0.0)
        self._agent_vel = (0.0, 0.0)

    def _on_floor(self, i: int) -> bool:
        return bool(self._support[i] < 0) and i != self._held

    def _sync_bodies(self) -> None:
        """Write the bookkeeping into Box2D: floor boxes are simulated, lifted ones are not."""
        self._restack()
        for i, body in enumerate(self._boxes):
            body.transform = ((float(self._xy[i, 0]), float(self._xy[i, 1])), 0.0)
            body.linearVelocity = (float(self._vel[i, 0]), float(self._vel[i, 1]))
            self._simulate(i, self._on_floor(i))
        self._agent.transform = (self._agent_xy, 0.0)
        self._agent.linearVelocity = self._agent_vel

    def _overlap_area(self, i: int, j: int) -> float:
        """Area shared by the footprints of boxes i and j; 0 unless they overlap by more than
        ``OVERLAP_TOLERANCE`` in both x and y (touching is not overlapping)."""
        side = 2.0 * self.half
        dx = side - abs(self._xy[i, 0] - self._xy[j, 0])
        dy = side - abs(self._xy[i, 1] - self._xy[j, 1])
        return dx * dy if dx > OVERLAP_TOLERANCE and dy > OVERLAP_TOLERANCE else 0.0

    def levels(self) -> np.ndarray:
        """Stack level of every box: 0 on the floor, 1 + the level of its support otherwise."""
        return self._objects[:, 2].astype(np.int64)

    def _restack(self) -> None:
        """Recompute the levels, the held flags and the bottom-up order after a change of support."""
        z = [len(self._below(i)) for i in range(self.num_objects)]
        self._objects[:, 2] = z
        self._objects[:, 5] = 0.0
        if self._held >= 0:
            self._objects[self._held, 5] = 1.0
        support = self._support.tolist()
        self._floor = [(self._rows[i], self._boxes[i]) for i in range(self.num_objects) if self._on_floor(i)]
        self._stacked = [(i, support[i]) for i in sorted(range(self.num_objects), key=z.__getitem__) if support[i] >= 0]

    def _below(self, i: int) -> list[int]:
        """The boxes under box i, nearest first: its support, that box's support, ..."""
        below, s = [], self._support[i]
        while s >= 0:
            below.append(int(s))
            s = self._support[s]
        return below

    def _top_of_stack(self, i: int) -> int:
        """The box at the top of the stack that box i belongs to (the held box excluded)."""
        above = {int(s): j for j, s in enumerate(self._support) if s >= 0 and j != self._held}
        while i in above:
            i = above[i]
        return i

    def _simulate(self, i: int, on: bool) -> None:
        """Box i on the floor, simulated, or lifted: then its body stays, still and colliding with
        nothing. No body is ever switched off, so none loses the broad-phase proxy id it was built
        with; Box2D orders new contacts by those ids, and with the contacts rebuilt before every
        step (``physics.refresh_contacts``) a live world and a restored one solve them alike."""
        fixture = self._boxes[i].fixtures[0]
        category = fixture.filterData
        category.maskBits = BOX_MASK if on else 0
        fixture.filterData = category  # Box2D re-filters the body's contacts
        if not on:
            self._boxes[i].linearVelocity = (0.0, 0.0)

    def _release(self, vx: float, vy: float) -> None:
        i, self._held = self._held, -1
        self._touching = frozenset()
        if self._support[i] >= 0:  # back on the box it rested on
            self._xy[i] = self._xy[self._support[i]]
        else:  # on the floor, with the cursor's velocity
            body = self._boxes[i]
            self._simulate(i, True)
            body.transform = ((float(self._xy[i, 0]), float(self._xy[i, 1])), 0.0)
            body.linearVelocity = (vx, vy)
        self._restack()

    def _grab(self) -> None:
        ax, ay = self._agent_xy
        offset = np.abs(self._xy - (ax, ay))  # per box: |dx|, |dy| from the cursor to its centre
        under = np.flatnonzero(footprint_gap(offset, self.half) <= self.grab_radius)
        if not len(under):
            return
        z, nearest = self.levels(), offset.max(axis=1)
        i = int(max(under, key=lambda k: (z[k], -nearest[k], -k)))
        self._held = i
        self._held_offset = (self._xy[i, 0] - ax, self._xy[i, 1] - ay)
        self._simulate(i, False)
        self._touching = frozenset(self._below(i))  # the stack it rests on is not "moved against"
        self._restack()

    def _place_held(self) -> None:
        i = self._held
        now = [j for j in range(self.num_objects) if j != i and self._overlap_area(i, j) > 0.0]
        new = [j for j in now if j not in self._touching]
        if not new:
            self._touching = frozenset(now)
            return
        target = self._top_of_stack(max(new, key=lambda j: (self._overlap_area(i, j), -j)))
        self._support[i] = target
        self._xy[i] = self._xy[target]
        self._held = -1
        self._touching = frozenset()
        self._restack()

    def step(self, action):
        if self._world is None:
            raise RuntimeError("call reset() before step()")
        vx, vy, grab = validation.check_action(action, ACTION_COLUMNS)
        vx, vy = MAX_SPEED * vx, MAX_SPEED * vy
        a_support = int(self._support[self._goal_a])

        if self._held >= 0 and grab <= 0.0:
            self._release(vx, vy)
        if self._held < 0 and grab > 0.0:
            self._grab()

        self._agent.linearVelocity = (vx, vy)
        before = self._agent_xy
        # every step starts from contacts rebuilt from the poses alone, as after set_state, so that
        # the solver visits them in the same order in a live world and a restored one
        physics.refresh_contacts(self._world, self._bodies)
        self._world.Step(DT, physics.VELOCITY_ITERATIONS, physics.POSITION_ITERATIONS)
        p, v = physics.get_position(self._agent), physics.get_velocity(self._agent)
        self._agent_xy = (physics.vec_x(p), physics.vec_y(p))
        self._agent_vel = (physics.vec_x(v), physics.vec_y(v))

        self._read_floor_boxes()
        if self._held >= 0:
            self._stop_at_walls(before)
            i = self._held
            self._xy[i] = (self._agent_xy[0] + self._held_offset[0], self._agent_xy[1] + self._held_offset[1])
            self._vel[i] = self._agent_vel
        for i, s in self._stacked:
            if i == self._held:
                if self._overlap_area(i, s) <= 0.0:
                    self._support[i] = -1  # slid off: carried at level 0 from now on
                    self._restack()
                continue
            self._xy[i] = self._xy[s]
            self._vel[i] = self._vel[s]
        if self._held >= 0:
            self._place_held()

        obs = self._observation()
        success = self._is_success()
        return obs, float(success), False, False, self._info(success, placed=success and a_support != self._goal_b)

    def _stop_at_walls(self, before: tuple[float, float]) -> None:
        """A cursor that carries a box stops where the box meets a wall: the box keeps its grab
        offset (so where it is tells where the cursor holds it) and both report the velocity of
        the motion that happened."""
        lim = ARENA_HALF - self.half
        xy, vel, stopped = list(self._agent_xy), list(self._agent_vel), False
        for k in range(2):
            low, high = -lim - self._held_offset[k], lim - self._held_offset[k]
            if not low <= xy[k] <= high:
                xy[k] = min(high, max(low, xy[k]))
                vel[k] = (xy[k] - before[k]) / DT
                stopped = True
        if stopped:
            self._agent_xy, self._agent_vel = tuple(xy), tuple(vel)
            self._agent.transform = (self._agent_xy, 0.0)
            self._agent.linearVelocity = self._agent_vel

    def _read_floor_boxes(self) -> None:
        """Copy the simulated boxes' positions and velocities out of Box2D."""
        position, velocity, x, y = physics.get_position, physics.get_velocity, physics.vec_x, physics.vec_y
        for row, body in self._floor:
            p, v = position(body), velocity(body)
            row[0], row[1], row[3], row[4] = x(p), y(p), x(v), y(v)

    def _is_success(self) -> bool:
        return bool(self._support[self._goal_a] == self._goal_b)

    def _observation(self) -> dict[str, np.ndarray]:
        agent = np.array([self._agent_xy[0], self._agent_xy[1], float(self._held >= 0)], dtype=np.float32)
        return {"objects": self._objects.astype(np.float32), "agent": agent, "goal": self._goal.copy()}

    def _labels(self, success: bool, placed: bool) -> dict[str, bool]:
        a, b, support = self._goal_a, self._goal_b, self._support
        out = {
            "Grab-A": self._held == a,
            "Grab-B": self._held == b,
            "Place-AB": placed,
            "Stack-AB": success,
            "Stack-AX": bool(support[a] >= 0 and support[a] != b),
            "Stack-XB": any(support[j] == b for j in range(self.num_objects) if j != a),
        }
        return {"No-Event": not any(out.values()), **out}

    def _info(self, success: bool, placed: bool = False) -> dict[str, Any]:
        labels = self._labels(success, placed)
        return {"is_success": success, "support": self._support.copy(), "held": self._held, "labels": labels}

    def _place(self, objects: np.ndarray, agent: np.ndarray) -> None:
        self._xy[:] = objects
        self._agent_xy = (float(agent[0]), float(agent[1]))
        self._sync_bodies()

    def _random_layout(self, rng: np.random.Generator) -> np.ndarray:
        """Boxes on the floor, their footprints apart by a margin."""
        gap, lim = 2.0 * self.half + LAYOUT_MARGIN, ARENA_HALF - self.half - LAYOUT_MARGIN
        return self._scatter(rng, lim, gap, lambda dx, dy: max(abs(dx), abs(dy)), "boxes")

    def _check_layout(self, objects: np.ndarray) -> None:
        lim = ARENA_HALF - self.half
        if np.any(np.abs(objects) > lim + 1e-9):
            raise ValueError(f"layout 'objects' must keep every box inside the arena: |x|, |y| <= {lim:.3f}")
        side = 2.0 * self.half
        for i in range(self.num_objects):
            for j in range(i):
                if np.all(np.abs(objects[i] - objects[j]) < side):
                    raise ValueError(
                        f"layout 'objects': boxes {j} and {i} overlap (their centres are closer than "
                        f"the box side {side:.3f} in both x and y)"
                    )

    def get_state(self) -> dict[str, Any]:
        """A snapshot of everything that decides the future: restore it with :meth:`set_state`."""
        if self._world is None:
            raise RuntimeError("call reset() before get_state()")
        self._read_floor_boxes()  # exact Box2D values, not the float32 observation
        return {
            **self._arguments(),
            "goal": self._goal.copy(),
            "xy": self._xy.copy(),
            "vel": self._vel.copy(),
            "support": self._support.copy(),
            "held": self._held,
            "held_offset": tuple(self._held_offset),
            "touching": tuple(sorted(self._touching)),
            "agent_xy": tuple(self._agent_xy),
            "agent_vel": tuple(self._agent_vel),
        }

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a snapshot from :meth:`get_state` (of this env or one with the same arguments).
        A snapshot that no play could reach raises ``ValueError`` naming the field, and the env
        is left as it was."""
        state = self._check_state(state)
        if self._world is None:
            self._build_world()
        self._set_goal(state["goal"])
        self._xy[:] = state["xy"]
        self._vel[:] = state["vel"]
        self._support[:] = state["support"]
        self._held = state["held"]
        self._held_offset = tuple(state["held_offset"])
        self._touching = frozenset(state["touching"])
        self._agent_xy = tuple(state["agent_xy"])
        self._agent_vel = tuple(state["agent_vel"])
        self._sync_bodies()

    def _check_state(self, state: dict[str, Any]) -> dict[str, Any]:
        """Every field of a snapshot checked (shape, range, finiteness, consistency), as plain values."""
        self._check_snapshot(state, STATE_KEYS)
        n, v = self.num_objects, 2.0 * MAX_SPEED
        out = {"goal": validation.state_goal(state, n), "held": validation.state_index(state, "held", n)}
        out["xy"] = validation.state_array(state, "xy", (n, 2), ARENA_HALF - self.half + WALL_SLACK)
        out["vel"] = validation.state_array(state, "vel", (n, 2), v)
        out["agent_xy"] = validation.state_array(state, "agent_xy", (2,), ARENA_HALF - AGENT_RADIUS + WALL_SLACK)
        out["agent_vel"] = validation.state_array(state, "agent_vel", (2,), v)
        out["held_offset"] = offset = validation.state_array(state, "held_offset", (2,), self.half + self.grab_radius + 1e-6)
        if out["held"] >= 0 and footprint_gap(offset, self.half) > self.grab_radius + 1e-6:
            raise ValueError(f"state['held_offset'] {offset.tolist()} puts the held box out of the cursor's reach ({self.grab_radius})")
        support = out["support"] = validation.state_array(state, "support", (n,), n - 1, integer=True)
        held = out["held"]
        for i in range(n):  # the supports form stacks: no cycle, at most one box on each box, none on the held one
            seen, s = {i}, support[i]
            while s >= 0:
                if s in seen:
                    raise ValueError(f"state['support'] must form stacks, got a cycle through box {i}: {support.tolist()}")
                seen.add(s)
                s = support[s]
        on = support[support >= 0]
        if len(np.unique(on)) != len(on) or held in on:
            raise ValueError(f"state['support'] must put at most one box on each box and none on the held one, got {support.tolist()}")
        for i in np.flatnonzero(support >= 0):
            if i != held and not np.allclose(out["xy"][i], out["xy"][support[i]], atol=1e-6):
                raise ValueError(f"state['xy'] of box {i} must equal that of box {support[i]}, which it rests on")
        touching = validation.state_array(state, "touching", (None,), n - 1, integer=True)
        if held < 0 and len(touching) or len(np.unique(touching)) != len(touching) or np.any(touching < 0) or held in touching:
            raise ValueError(f"state['touching'] must be distinct boxes other than the held one (none when nothing is held), got {touching.tolist()}")
        out["touching"] = tuple(touching.tolist())
        return out

    def intervene(self, state: dict[str, Any], index: int, row) -> dict[str, Any]:
        """The snapshot ``state`` with box ``index`` moved to where observation row ``row``
        (x, y, z, vx, vy, held) puts it: on the floor at (x, y) with that velocity. A held box is
        let go; the box that rested on it drops to the floor where it is (with what it carries).
        This is the counterfactual "had B been elsewhere" of the simulator oracle."""
        state = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in state.items()}
        lim = ARENA_HALF - self.half
        state["xy"][index] = np.clip(np.asarray(row[:2], dtype=np.float64), -lim, lim)
        state["vel"][index] = np.clip(np.asarray(row[3:5], dtype=np.float64), -2.0 * MAX_SPEED, 2.0 * MAX_SPEED)
        state["support"][index] = -1
        state["support"][state["support"] == index] = -1
        if state["held"] == index:
            state["held"], state["touching"] = -1, ()
        elif state["held"] >= 0:
            state["touching"] = tuple(k for k in state["touching"] if k != index)
        return state

    def _draw(self, canvas: rendering.Canvas) -> None:
        z = self.levels()
        a, b = self._goal
        lift = np.array([-0.3, 0.3]) * self.half  # each level is drawn up and to the left
        h = self.half
        square = np.array([[-h, -h], [h, -h], [h, h], [-h, h]])
        for i in sorted(range(self.num_objects), key=lambda k: (k == self._held, z[k])):
            base = rendering.GOAL_A if i == a else rendering.GOAL_B if i == b else rendering.OTHER
            level = int(z[i]) + (1 if i == self._held else 0)  # a held box is drawn lifted
            centre = self._xy[i] + lift * level
            if level > 0:  # its shadow on what lies below
                canvas.polygon(square + centre - 0.5 * lift, (90, 90, 90))
            canvas.polygon(square + centre, rendering.shade(base, level), outline=(30, 30, 30), width=2)
        ax, ay = self._agent_xy
        canvas.circle(ax, ay, AGENT_RADIUS, rendering.AGENT, width=0 if self._held >= 0 else 3)


class StackingBoxV0Env(StackingBoxEnv):
    """``coil/StackingBox-v0``: as :class:`StackingBoxEnv`, but the cursor grabs only a box whose
    footprint contains its centre (see "Version History" there)."""

    grab_radius = 0.0
