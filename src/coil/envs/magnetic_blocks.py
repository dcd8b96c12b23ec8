"""Magnetic Blocks: the hard environment of COIL (AAAI-24), section "Experiments / Environments",
with the state labels of section "Analysis of COIL-SF Reward".

An embodied cursor pushes, turns and grabs square blocks on a damped, gravity-free floor; two blocks
whose facing edges meet parallel snap together and stay welded (the attachment decisions are the C++
kernel ``coil._magnet``). The interaction the goal (A, B) asks for is "A and B are connected".
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from coil.envs import magnet, physics, rendering, validation
from coil.envs.base import ObjectEnv
from coil.envs.physics import b2

ARENA_HALF = 3.0  # the floor is [-3, 3]^2 world units
BLOCK_HALF = 0.3  # half side of a block at object_scale 1.0
BLOCK_DENSITY = 1.0
BLOCK_DAMPING = 4.0  # floor friction on blocks: linear and angular damping, 1/s
AGENT_RADIUS = 0.15
AGENT_DENSITY = 5.0  # the agent weighs about as much as a block
AGENT_LINEAR_DAMPING = 4.0
AGENT_ANGULAR_DAMPING = 7.5  # Box2D damps by (1 - dt * damping) per step: keep it well below FPS * SUBSTEPS
MAX_FORCE = 2.5  # at |action| = 1, newtons (world units, kg, s)
MAX_TORQUE = 1.0
GRAB_REACH = 0.08  # a block this close to the agent's rim can be grabbed
FPS = 10
DT = 1.0 / FPS
SUBSTEPS = 1  # Box2D steps per environment step (2 stiffens welds a little, at twice the cost)
FRICTION = 0.3
# Default magnet tolerances; the gap scales with the block size on top of Box2D's polygon skin,
# which keeps blocks pushed together about 0.015-0.02 apart at every size.
ANGLE_TOLERANCE = math.radians(10.0)
GAP_SKIN, GAP_PER_HALF = 0.025, 0.1  # default gap: GAP_SKIN + GAP_PER_HALF * half side
GAP_TOLERANCE = GAP_SKIN + GAP_PER_HALF * BLOCK_HALF  # at object_scale 1
MIN_EDGE_OVERLAP = 0.5
LAYOUT_MARGIN = 0.05

OBJECT_COLUMNS = ("x", "y", "cos", "sin", "vx", "vy", "omega", "held", "connections")
AGENT_COLUMNS = ("x", "y", "cos", "sin", "vx", "vy", "omega", "holding")
ACTION_COLUMNS = ("force_x", "force_y", "torque", "grab")
LAYOUT_COLUMNS = ("x", "y", "angle")
LABELS = ("No-Event", "Grab-A", "Grab-B", "Connect-AB", "Connect-AB-Only", "Connect-AX", "Connect-BX")
STATE_KEYS = ("num_objects", "object_scale", "angle_tolerance", "gap_tolerance", "min_edge_overlap", "goal", "bodies", "joints", "connected", "held")
WALL_SLACK = 0.05  # how far a snapshot's footprint may reach into a wall (Box2D's skin lets it 0.01-0.02)
WELD_SLACK = 1.0  # how far a snapshot's weld may be off its anchors (world units plus radians; play reaches about 0.25)

# Box2D moves a body at most this far / turns it at most this much per Box2D step.
MAX_SPEED = float(b2.maxTranslation) * FPS * SUBSTEPS
MAX_ANGULAR_SPEED = float(b2.maxRotation) * FPS * SUBSTEPS


class MagneticBlocksEnv(ObjectEnv):
    """
    ## Description
    A top-down, gravity-free, damped square arena ``[-3, 3]^2`` (world units) holds
    ``num_objects`` square blocks at random positions and angles, and an embodied round agent with
    its own orientation. The agent collides with the blocks and the walls: it can push blocks, and
    it can grab the block it touches (or one within ``GRAB_REACH`` of its rim), which welds the
    block to it, so that moving and turning the agent moves and turns the block. Releasing the
    grab removes that weld.

    Blocks are magnetic. After every step the kernel ``coil._magnet`` looks at every pair of
    blocks: two blocks whose facing edges are parallel within ``angle_tolerance``, at most
    ``gap_tolerance`` apart and sharing at least ``min_edge_overlap`` of the shorter edge are
    connected: one side is snapped flush against the other (the side not holding the agent; else
    the smaller compound) and a weld joint is created. Connections last for the episode, so
    connected blocks move as one compound. Blocks whose edges are not parallel just push each other.

    ## Action Space
    ``Box(-1, 1, (4,), float32)``: force on the agent in world x and y (times ``MAX_FORCE``),
    torque (times ``MAX_TORQUE``), and grab (a block is held while this is > 0). Forces are applied
    to the agent's body; nothing is teleported except by the magnet's snap. Values outside
    [-1, 1] are clipped. An action of the wrong shape, or with NaN or inf, raises ``ValueError``.

    ## Observation Space
    ``Dict`` with

    - ``"objects"``: float32 ``(N, 9)``, one row per block: ``x``, ``y`` (world units, the centre),
      ``cos``, ``sin`` (of the block's angle), ``vx``, ``vy`` (world units per second), ``omega``
      (radians per second), ``held`` (1.0 for the block the agent holds) and ``connections`` (how
      many blocks it is directly connected to).
    - ``"agent"``: float32 ``(8,)``: ``x``, ``y``, ``cos``, ``sin``, ``vx``, ``vy``, ``omega`` and
      ``holding`` (1.0 while a block is held).
    - ``"goal"``: ``MultiDiscrete([N, N])``, the pair ``(A, B)``, ``A != B``.

    ## Rewards
    1.0 on every step at which A and B are directly connected (Sparse-GT), else 0.0.

    ## Starting State
    Blocks at uniformly random positions (no two within ``sqrt(2)`` block sides of each other, so
    none touch) and uniformly random angles; the agent at a random free position and angle; the goal
    drawn uniformly among ordered pairs of distinct blocks. ``reset(options={"goal": (A, B),
    "layout": {"objects": (N, 3) x, y, angle, "agent": (2,) x, y or (3,) x, y, angle}})`` fixes
    either or both; a layout whose blocks or agent overlap is rejected.

    ## Episode End
    No termination. Truncation after ``max_episode_steps`` (150 when made with ``gym.make``).

    ## Info
    ``"is_success"`` (A and B directly connected), ``"connected"`` (bool ``(N, N)``, symmetric:
    direct connections), ``"held"`` (index of the held block, or -1), and ``"labels"``: the paper's
    state labels relative to the goal (A, B), as booleans (several can hold at once):

    | label | holds when |
    |---|---|
    | ``Grab-A`` | the agent is grabbing A |
    | ``Grab-B`` | the agent is grabbing B |
    | ``Connect-AB`` | A and B are connected (directly) |
    | ``Connect-AB-Only`` | A and B are connected and no other pair of blocks is |
    | ``Connect-AX`` | A is connected to a block other than B |
    | ``Connect-BX`` | B is connected to a block other than A |
    | ``No-Event`` | none of the six above |

    ## Arguments
    ``num_objects`` (2 to 8, default 4); ``object_scale`` (block size relative to the default
    side of 0.6 world units, in [0.25, 1.5]; the paper uses 1.0, 0.66 and 0.33);
    ``angle_tolerance`` (radians, default 10 degrees); ``gap_tolerance`` (world units, default
    ``0.025 + 0.1 * half side``, so 0.055 at scale 1.0 and 0.035 at scale 0.33);
    ``min_edge_overlap`` (fraction of the shorter edge, default 0.5); ``render_mode``
    (``"rgb_array"`` or ``"human"``).

    ## Replay
    ``env.unwrapped.get_state()`` returns a snapshot (bodies, welds, the grab, connections) and
    ``set_state(state)`` restores it on this env or on another one made with the same arguments:
    stepping from the restored state repeats the original's observations exactly. For that every
    step starts from contacts rebuilt from the poses and joints alone, as a restored world has them
    (since 2026-12-18; before, a block just let go passed into the agent for a few steps, and 0.2-3%
    of replayed steps differed). A snapshot no play could reach raises ``ValueError``.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": FPS}
    LABELS = LABELS  # the names of info["labels"], in the paper's order
    arena_half, agent_radius = ARENA_HALF, AGENT_RADIUS
    init_args = ("num_objects", "object_scale", "angle_tolerance", "gap_tolerance", "min_edge_overlap")
    layout_columns, agent_columns, object_columns, agent_observation_columns = LAYOUT_COLUMNS, ("x", "y", "angle"), OBJECT_COLUMNS, AGENT_COLUMNS

    def __init__(
        self,
        num_objects: int = 4,
        object_scale: float = 1.0,
        angle_tolerance: float = ANGLE_TOLERANCE,
        gap_tolerance: float | None = None,
        min_edge_overlap: float = MIN_EDGE_OVERLAP,
        render_mode: str | None = None,
    ):
        self._check_common(num_objects, object_scale, render_mode, BLOCK_HALF)
        if gap_tolerance is None:
            gap_tolerance = GAP_SKIN + GAP_PER_HALF * self.half
        self.angle_tolerance = validation.check_real("angle_tolerance", angle_tolerance, 0.0, math.pi / 4)
        self.gap_tolerance = validation.check_real("gap_tolerance", gap_tolerance, 0.0, self.half)
        self.min_edge_overlap = validation.check_real("min_edge_overlap", min_edge_overlap, 0.0, 1.0)

        a, v, w, top = ARENA_HALF, MAX_SPEED, MAX_ANGULAR_SPEED, self.num_objects - 1
        objects = ([-a, -a, -1, -1, -v, -v, -w, 0, 0], [a, a, 1, 1, v, v, w, 1, top])
        self._make_spaces(objects, agent=([-a, -a, -1, -1, -v, -v, -w, 0], [a, a, 1, 1, v, v, w, 1]), action_dim=4)

    def _build_world(self) -> None:
        """A fresh world each episode, so that an episode never depends on the previous one."""
        self._world = world = physics.make_world(ARENA_HALF)
        self._blocks = []
        for _ in range(self.num_objects):
            # bullet: continuous collision, so a block pushed fast stops at another's face
            body = world.CreateDynamicBody(
                position=(0.0, 0.0), allowSleep=False, bullet=True, linearDamping=BLOCK_DAMPING, angularDamping=BLOCK_DAMPING
            )
            mask = physics.CATEGORY_WALL | physics.CATEGORY_OBJECT | physics.CATEGORY_AGENT
            body.CreatePolygonFixture(
                box=(self.half, self.half), density=BLOCK_DENSITY, friction=FRICTION, categoryBits=physics.CATEGORY_OBJECT, maskBits=mask
            )
            self._blocks.append(body)
        self._agent = world.CreateDynamicBody(
            position=(0.0, 0.0), allowSleep=False, linearDamping=AGENT_LINEAR_DAMPING, angularDamping=AGENT_ANGULAR_DAMPING
        )
        mask = physics.CATEGORY_WALL | physics.CATEGORY_OBJECT
        self._agent.CreateCircleFixture(
            radius=AGENT_RADIUS, density=AGENT_DENSITY, friction=FRICTION, categoryBits=physics.CATEGORY_AGENT, maskBits=mask
        )
        self._bodies = self._blocks + [self._agent]  # every dynamic body, in creation order
        n = self.num_objects
        # x, y, angle, half, vx, vy, omega of every block (angle unwrapped, as Box2D keeps it);
        # its first four columns are the magnet kernel's input
        self._pose = np.zeros((n, 7))
        self._connected = np.zeros((n, n), dtype=bool)
        self._welds: dict[tuple[int, int], b2.weldJoint] = {}  # block pairs welded by the magnet
        self._held = -1
        self._grab_joint = None

    def _read_bodies(self) -> None:
        """Copy every block's and the agent's state out of Box2D."""
        rows, half = [], self.half
        position, velocity, angle, spin = physics.get_position, physics.get_velocity, physics.get_angle, physics.get_spin
        x, y = physics.vec_x, physics.vec_y
        for body in self._blocks:
            p, v = position(body), velocity(body)
            rows.append((x(p), y(p), angle(body), half, x(v), y(v), spin(body)))
        self._rows = rows
        self._pose = np.array(rows)
        body = self._agent
        p, v = position(body), velocity(body)
        self._agent_pose = (x(p), y(p), angle(body), x(v), y(v), spin(body))

    def _events_changed(self) -> None:
        """Recompute what depends only on the grab and the connections (not on motion)."""
        self._degree = self._connected.sum(axis=1).tolist()
        self._labels = self._compute_labels()

    def _weld(self, body_a, body_b, local_a=None, local_b=None, reference_angle=None):
        """A rigid weld between two bodies, at their current relative pose unless given."""
        if local_a is None:
            mid = (body_a.worldCenter + body_b.worldCenter) * 0.5
            local_a, local_b = body_a.GetLocalPoint(mid), body_b.GetLocalPoint(mid)
            reference_angle = body_b.angle - body_a.angle
        anchors = {"localAnchorA": tuple(local_a), "localAnchorB": tuple(local_b), "referenceAngle": float(reference_angle)}
        return self._world.CreateWeldJoint(bodyA=body_a, bodyB=body_b, collideConnected=False, **anchors)

    def _grab(self) -> None:
        """Weld the block nearest to the agent's rim, if it is within reach."""
        ax, ay = self._agent_pose[:2]
        reach = (self.half * math.sqrt(2) + AGENT_RADIUS + GRAB_REACH) ** 2
        near = [i for i, r in enumerate(self._rows) if (r[0] - ax) ** 2 + (r[1] - ay) ** 2 <= reach]
        if not near:  # the common case, decided without geometry
            return
        gaps = _point_square_distances((ax, ay), self._pose[near, :3], self.half) - AGENT_RADIUS
        k = int(np.argmin(gaps))
        if gaps[k] > GRAB_REACH:
            return
        i = near[k]
        self._held = i
        self._grab_joint = self._weld(self._agent, self._blocks[i])
        self._events_changed()

    def _release(self) -> None:
        self._world.DestroyJoint(self._grab_joint)
        self._grab_joint = None
        self._held = -1
        self._events_changed()

    def _magnetise(self) -> None:
        """Connect every new qualifying pair: snap one side flush, then weld (outside Box2D's step)."""
        found = magnet.find_connections(self._pose[:, :4], self.angle_tolerance, self.gap_tolerance, self.min_edge_overlap)
        if not len(found.pairs):
            return
        new = [(i, j, pose) for (i, j), pose in zip(found.pairs.tolist(), found.poses) if not self._connected[i, j]]
        for i, j, pose in new:
            comp_i, comp_j = _joined(self._connected, i), _joined(self._connected, j)  # the compounds welded rigid
            if j not in comp_i:
                self._snap(i, j, pose, comp_i, comp_j)
                self._welds[(i, j)] = self._weld(self._blocks[i], self._blocks[j])
            # blocks already in one compound are rigid together: mark the contact, weld nothing
            self._connected[i, j] = self._connected[j, i] = True
        if new:
            self._events_changed()

    def _snap(self, i: int, j: int, pose_j: np.ndarray, comp_i: set[int], comp_j: set[int]) -> None:
        """Move j's compound by the rigid motion that puts j at ``pose_j``, or i's compound by its
        inverse (the same relative result), whichever does not carry the agent, else the smaller."""
        xj, yj, aj = self._pose[j, :3]
        turn = float(pose_j[2]) - aj
        move_i = self._held in comp_j or (self._held not in comp_i and len(comp_i) < len(comp_j))
        if move_i:
            centre, target, turn, moved = (pose_j[0], pose_j[1]), (xj, yj), -turn, comp_i
        else:
            centre, target, moved = (xj, yj), (pose_j[0], pose_j[1]), comp_j
        c, s = math.cos(turn), math.sin(turn)
        bodies = [self._blocks[k] for k in moved]
        if self._held in moved:
            bodies.append(self._agent)
        for body in bodies:
            p = body.position
            dx, dy = p.x - centre[0], p.y - centre[1]
            body.transform = ((target[0] + c * dx - s * dy, target[1] + s * dx + c * dy), body.angle + turn)
        self._read_bodies()

    def step(self, action):
        if self._world is None:
            raise RuntimeError("call reset() before step()")
        fx, fy, torque, grab = validation.check_action(action, ACTION_COLUMNS)
        if self._held >= 0 and grab <= 0.0:
            self._release()
        if self._held < 0 and grab > 0.0:
            self._grab()
        force, torque = (MAX_FORCE * fx, MAX_FORCE * fy), MAX_TORQUE * torque
        agent = self._agent
        # every step starts from contacts rebuilt from the poses and joints alone, as after set_state
        physics.refresh_contacts(self._world, self._bodies)
        for _ in range(SUBSTEPS):
            agent.ApplyForceToCenter(force, True)
            agent.ApplyTorque(torque, True)
            self._world.Step(DT / SUBSTEPS, physics.VELOCITY_ITERATIONS, physics.POSITION_ITERATIONS)
        self._read_bodies()
        self._magnetise()
        success = self._is_success()
        return self._observation(), float(success), False, False, self._info(success)

    def _is_success(self) -> bool:
        return bool(self._connected[self._goal_a, self._goal_b])

    def _observation(self) -> dict[str, np.ndarray]:
        held, cos, sin, degree = self._held, math.cos, math.sin, self._degree
        # rows are (x, y, angle, half, vx, vy, omega); the observation shows cos and sin of the angle
        objects = np.array(
            [(r[0], r[1], cos(r[2]), sin(r[2]), r[4], r[5], r[6], float(i == held), degree[i]) for i, r in enumerate(self._rows)],
            dtype=np.float32,
        )
        x, y, a, vx, vy, w = self._agent_pose
        agent = np.array([x, y, math.cos(a), math.sin(a), vx, vy, w, float(self._held >= 0)], dtype=np.float32)
        return {"objects": objects, "agent": agent, "goal": self._goal.copy()}

    def _compute_labels(self) -> dict[str, bool]:
        a, b, c = self._goal_a, self._goal_b, self._connected
        ab = bool(c[a, b])
        degree_a, degree_b = self._degree[a], self._degree[b]
        out = {
            "Grab-A": self._held == a,
            "Grab-B": self._held == b,
            "Connect-AB": ab,
            "Connect-AB-Only": ab and sum(self._degree) == 2,
            "Connect-AX": degree_a - ab > 0,
            "Connect-BX": degree_b - ab > 0,
        }
        return {"No-Event": not any(out.values()), **out}

    def _info(self, success: bool) -> dict[str, Any]:
        return {"is_success": success, "connected": self._connected.copy(), "held": self._held, "labels": dict(self._labels)}

    def _place(self, objects: np.ndarray, agent: np.ndarray) -> None:
        for body, (x, y, a) in zip(self._blocks, objects):
            body.transform = ((float(x), float(y)), float(a))
        self._agent.transform = ((float(agent[0]), float(agent[1])), float(agent[2]) if len(agent) == 3 else 0.0)
        self._read_bodies()
        self._events_changed()

    def _random_layout(self, rng: np.random.Generator) -> np.ndarray:
        """Blocks at random angles, their circumscribed circles apart by a margin: no two touch."""
        lim, gap = ARENA_HALF - self.half * math.sqrt(2) - LAYOUT_MARGIN, 2 * self.half * math.sqrt(2) + LAYOUT_MARGIN
        xy = self._scatter(rng, lim, gap, math.hypot, "blocks")
        return np.hstack([xy, rng.uniform(-math.pi, math.pi, size=(self.num_objects, 1))])

    def _random_agent(self, rng: np.random.Generator, objects: np.ndarray) -> np.ndarray:
        lim = ARENA_HALF - AGENT_RADIUS - LAYOUT_MARGIN
        for _ in range(10000):
            p = rng.uniform(-lim, lim, size=2)
            if np.all(_point_square_distances(p, objects, self.half) > AGENT_RADIUS + LAYOUT_MARGIN):
                return np.array([*p, rng.uniform(-math.pi, math.pi)])
        raise RuntimeError("could not place the agent clear of the blocks")

    def _check_layout(self, objects: np.ndarray) -> None:
        for i, (x, y, a) in enumerate(objects):
            reach = _square_reach(a, self.half)
            if abs(x) + reach > ARENA_HALF + 1e-9 or abs(y) + reach > ARENA_HALF + 1e-9:
                raise ValueError(f"layout 'objects': block {i} at ({x:.3f}, {y:.3f}) is not inside the arena [-{ARENA_HALF}, {ARENA_HALF}]^2")
        # blocks may touch (a connected pair does) but not overlap: shrink them a hair and test
        shrunk = np.hstack([objects, np.full((len(objects), 1), self.half - 1e-6)])
        for i in range(len(objects)):
            for j in range(i):
                if magnet.square_distance(shrunk[i], shrunk[j]) == 0.0:
                    raise ValueError(f"layout 'objects': blocks {j} and {i} overlap")

    def _check_agent(self, agent: np.ndarray, objects: np.ndarray) -> None:
        super()._check_agent(agent, objects)
        inside = np.flatnonzero(_point_square_distances(agent[:2], objects, self.half) < AGENT_RADIUS - 1e-6)
        if inside.size:
            raise ValueError(f"layout 'agent' overlaps block {inside[0]}")

    def get_state(self) -> dict[str, Any]:
        """A snapshot of everything that decides the future: restore it with :meth:`set_state`."""
        if self._world is None:
            raise RuntimeError("call reset() before get_state()")
        bodies = self._bodies
        joints = []
        # in creation order (pybox2d lists Box2D's newest-first list reversed), so that a restored
        # world, creating them in this order, solves them in the same order
        for joint in self._world.joints:
            a, b = bodies.index(joint.bodyA), bodies.index(joint.bodyB)
            joints.append((a, b, tuple(joint.GetLocalAnchorA()), tuple(joint.GetLocalAnchorB()), joint.GetReferenceAngle()))
        return {
            **self._arguments(),
            "goal": self._goal.copy(),
            "bodies": np.array([(*b.position, b.angle, *b.linearVelocity, b.angularVelocity) for b in bodies]),
            "joints": joints,
            "connected": self._connected.copy(),
            "held": self._held,
        }

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a snapshot from :meth:`get_state` (of this env or one with the same arguments).
        A snapshot that no play could reach raises ``ValueError`` naming the field, and the env
        is left as it was."""
        self._check_state(state)
        self._build_world()
        self._set_goal(state["goal"])
        bodies = self._bodies
        for body, (x, y, a, vx, vy, w) in zip(bodies, np.asarray(state["bodies"], dtype=np.float64)):
            body.transform = ((float(x), float(y)), float(a))
            body.linearVelocity = (float(vx), float(vy))
            body.angularVelocity = float(w)
        self._connected[:] = state["connected"]
        self._held = int(state["held"])
        agent = len(self._blocks)
        for a, b, local_a, local_b, ref in state["joints"]:  # pybox2d lists joints in creation order
            joint = self._weld(bodies[a], bodies[b], local_a, local_b, ref)
            if a == agent:
                self._grab_joint = joint
            else:
                self._welds[(a, b)] = joint
        self._read_bodies()
        self._events_changed()

    def _check_state(self, state: dict[str, Any]) -> None:
        """Every field of a snapshot checked: shapes, ranges, finiteness, and consistency (the
        connections symmetric and held together by welds, the held block the one the grab joint holds)."""
        self._check_snapshot(state, STATE_KEYS)
        n = self.num_objects
        validation.state_goal(state, n)
        held = validation.state_index(state, "held", n)
        bound = np.array([ARENA_HALF, ARENA_HALF, 1e6, MAX_SPEED, MAX_SPEED, MAX_ANGULAR_SPEED]) + 1e-6
        bodies = validation.state_array(state, "bodies", (n + 1, 6), np.tile(bound, (n + 1, 1)))
        reach = np.array([_square_reach(a, self.half) for a in bodies[:n, 2]])
        if np.any(np.abs(bodies[:n, :2]) + reach[:, None] > ARENA_HALF + WALL_SLACK):
            raise ValueError(f"state['bodies'] must keep every block inside the arena [-{ARENA_HALF}, {ARENA_HALF}]^2")
        if np.any(np.abs(bodies[n, :2]) > ARENA_HALF - AGENT_RADIUS + WALL_SLACK):
            raise ValueError("state['bodies'] must keep the agent (its last row) inside the arena")
        connected = validation.state_array(state, "connected", (n, n), 1.0, integer=True)
        if np.any(connected < 0) or np.any(connected != connected.T) or np.any(np.diag(connected)):
            raise ValueError(f"state['connected'] must be a symmetric 0/1 matrix with a zero diagonal, got {connected.tolist()}")
        joints = state["joints"]
        if not isinstance(joints, (list, tuple)):
            raise ValueError(f"state['joints'] must be a list of (body a, body b, anchor a, anchor b, angle), got {joints!r}")
        welded, grabbed = np.zeros((n, n), dtype=bool), []
        for joint in joints:
            try:
                a, b, anchor_a, anchor_b, angle = joint
                anchors = np.array([*anchor_a, *anchor_b, angle], dtype=np.float64)
            except (TypeError, ValueError):
                raise ValueError(f"state['joints'] entries must be (body a, body b, anchor a (2,), anchor b (2,), angle), got {joint!r}") from None
            if anchors.shape != (5,) or not np.all(np.isfinite(anchors)) or np.any(np.abs(anchors[:4]) > 2 * ARENA_HALF) or abs(anchors[4]) > 1e6:
                raise ValueError(f"state['joints'] anchors and angle must be finite and within the arena, got {joint!r}")
            if a == n and isinstance(b, (int, np.integer)) and 0 <= b < n:
                grabbed.append(int(b))
            elif isinstance(a, (int, np.integer)) and isinstance(b, (int, np.integer)) and 0 <= a < n and 0 <= b < n and a != b and connected[a, b]:
                welded[a, b] = welded[b, a] = True
            else:
                raise ValueError(f"state['joints'] must weld connected blocks, or hold one block by the agent (body {n}), got {joint!r}")
            if _weld_error(bodies[int(a)], bodies[int(b)], anchors) > WELD_SLACK:  # a weld holds its anchors together
                raise ValueError(f"state['joints'] entry {joint!r} does not hold its bodies where state['bodies'] puts them")
        if grabbed != ([held] if held >= 0 else []):
            raise ValueError(f"state['held'] is {held} but the agent's grab joints hold {grabbed}")
        for a, b in zip(*np.nonzero(connected)):
            if b not in _joined(welded, a):
                raise ValueError(f"state['connected'] joins blocks {a} and {b}, but no welds hold them together")

    def intervene(self, state: dict[str, Any], index: int, row) -> dict[str, Any]:
        """The snapshot ``state`` with block ``index`` moved to where observation row ``row``
        (x, y, cos, sin, vx, vy, omega, ...) puts it, with that velocity: its magnet welds and
        connections are cut, and if the agent held it the grab is released. This is the
        counterfactual "had B been elsewhere" of the simulator oracle."""
        x, y, c, s_, vx, vy, w = (float(v) for v in row[:7])
        bodies = np.array(state["bodies"], dtype=np.float64)
        bodies[index] = (x, y, math.atan2(s_, c), vx, vy, w)
        connected = np.array(state["connected"], dtype=bool)
        connected[index, :] = connected[:, index] = False
        joints = [j for j in state["joints"] if index not in (j[0], j[1])]
        held = -1 if state["held"] == index else state["held"]
        return {**state, "bodies": bodies, "connected": connected, "joints": joints, "held": held}

    def _draw(self, canvas: rendering.Canvas) -> None:
        a, b = self._goal_a, self._goal_b
        square = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=float) * self.half
        for i, (x, y, angle) in enumerate(self._pose[:, :3]):
            rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
            base = rendering.GOAL_A if i == a else rendering.GOAL_B if i == b else rendering.OTHER
            outline = rendering.AGENT if i == self._held else (30, 30, 30)
            canvas.polygon(square @ rot.T + (x, y), base, outline=outline, width=4 if i == self._held else 2)
        for i, j in zip(*np.nonzero(np.triu(self._connected))):
            canvas.line(self._pose[i, :2], self._pose[j, :2], (250, 200, 40), width=5)
        x, y, angle = self._agent_pose[:3]
        canvas.circle(x, y, AGENT_RADIUS, rendering.AGENT)
        tip = (x + AGENT_RADIUS * math.cos(angle), y + AGENT_RADIUS * math.sin(angle))
        canvas.line((x, y), tip, (255, 255, 255), width=3)


def _square_reach(angle: float, half: float) -> float:
    """Half the extent of a square turned by ``angle`` along x (and along y)."""
    return half * (abs(math.cos(angle)) + abs(math.sin(angle)))


def _joined(adjacency: np.ndarray, i: int) -> set[int]:
    """Everything joined to i through the bool (N, N) ``adjacency``, i included."""
    seen, todo = {i}, [i]
    while todo:
        for m in np.flatnonzero(adjacency[todo.pop()]).tolist():
            if m not in seen:
                seen.add(m)
                todo.append(m)
    return seen


def _point_square_distances(p, squares: np.ndarray, half: float) -> np.ndarray:
    """Distance from point p to each square (x, y, angle) rows of half side ``half``; 0 inside."""
    c, s = np.cos(squares[:, 2]), np.sin(squares[:, 2])
    dx, dy = p[0] - squares[:, 0], p[1] - squares[:, 1]
    lx = np.maximum(np.abs(c * dx + s * dy) - half, 0.0)
    ly = np.maximum(np.abs(-s * dx + c * dy) - half, 0.0)
    return np.hypot(lx, ly)


def _weld_error(body_a: np.ndarray, body_b: np.ndarray, joint: np.ndarray) -> float:
    """How far a weld (local anchors on a and b, reference angle) is from holding bodies a and b
    (rows x, y, angle, ...) where they are: the distance of its two world anchors plus its angle error."""
    def world(body, local):
        c, s = math.cos(body[2]), math.sin(body[2])
        return np.array([body[0] + c * local[0] - s * local[1], body[1] + s * local[0] + c * local[1]])

    gap = float(np.linalg.norm(world(body_a, joint[0:2]) - world(body_b, joint[2:4])))
    turn = (body_b[2] - body_a[2] - joint[4] + math.pi) % (2 * math.pi) - math.pi
    return gap + abs(turn)
