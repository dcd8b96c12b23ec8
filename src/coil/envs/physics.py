"""Box2D plumbing shared by coil's environments: the world, the walled arena, body snapshots.

Everything here serves exact replay (``get_state`` / ``set_state``) as much as simulation:
bodies never sleep and warm starting is off, because a snapshot cannot capture either, and
``refresh_contacts`` rebuilds the contacts (which Box2D keeps between steps) before a step.
"""

from __future__ import annotations

import warnings
from operator import attrgetter

with warnings.catch_warnings():
    # pybox2d's SWIG wrappers emit these three on import; nothing else is silenced.
    warnings.filterwarnings("ignore", "builtin type (SwigPyPacked|SwigPyObject|swigvarlink)", DeprecationWarning)
    import Box2D  # noqa: F401  (registers the SWIG types)
    from Box2D import b2

# Reading bodies, the largest cost of a step: ``body.position.x`` goes through two Python-level
# wrappers (a property, then SWIG's shadow method) before the C accessor; calling pybox2d's C
# accessors directly reads a body in about half the time (9 bodies: 15.6 -> 7.3 us). They are
# private names of the SWIG module of box2d 2.3.10 (the pinned version); any other build falls back
# to the public properties.
try:
    from Box2D import _Box2D

    get_position, get_velocity = _Box2D.b2Body___GetPosition, _Box2D.b2Body___GetLinearVelocity
    get_angle, get_spin = _Box2D.b2Body___GetAngle, _Box2D.b2Body___GetAngularVelocity
    vec_x, vec_y = _Box2D.b2Vec2_x_get, _Box2D.b2Vec2_y_get
except (ImportError, AttributeError):  # pragma: no cover - not the pinned pybox2d
    get_position, get_velocity, get_angle, get_spin = map(attrgetter, ("position", "linearVelocity", "angle", "angularVelocity"))
    vec_x, vec_y = attrgetter("x"), attrgetter("y")

# Collision categories: what collides with what is decided by these bits alone.
CATEGORY_WALL = 0x0001
CATEGORY_OBJECT = 0x0002
CATEGORY_AGENT = 0x0004

VELOCITY_ITERATIONS = 8
POSITION_ITERATIONS = 3


def make_world(arena_half: float, wall_thickness: float = 0.5) -> b2.world:
    """A gravity-free world with four static walls around the square [-arena_half, arena_half]^2."""
    world = b2.world(gravity=(0.0, 0.0), doSleep=False)
    world.warmStarting = False  # carried impulses are state that a snapshot cannot restore
    walls = world.CreateStaticBody(position=(0.0, 0.0))
    half_len = arena_half + 2 * wall_thickness
    offset = arena_half + wall_thickness
    for cx, cy, hx, hy in (
        (offset, 0.0, wall_thickness, half_len),
        (-offset, 0.0, wall_thickness, half_len),
        (0.0, offset, half_len, wall_thickness),
        (0.0, -offset, half_len, wall_thickness),
    ):
        walls.CreatePolygonFixture(box=(hx, hy, (cx, cy), 0.0), categoryBits=CATEGORY_WALL, maskBits=CATEGORY_OBJECT | CATEGORY_AGENT)
    return world


def refresh_contacts(world: b2.world, bodies) -> None:
    """Give ``bodies`` fresh broad-phase proxies and contacts, as a world just built would have them.

    Box2D keeps contacts between steps, and which contacts exist and in what order depends on the
    history: a contact is made only when a proxy leaves its fattened AABB (so none is made between
    two bodies whose weld was just destroyed until one of them moves far enough), and the solver
    visits the contacts in their order of creation. Call this before every ``Step`` where replay must
    be exact: turning each body off and on destroys its contacts and re-creates its proxies (under
    the same ids) around its current pose, and one pair search then makes every contact at once, in
    the broad phase's sorted pair order, so that a live world and a restored one step alike.
    """
    for body in bodies:  # one body at a time, so that each proxy gets its own id back
        body.active = False
        body.active = True
    world.contactManager.FindNewContacts()
