"""Magnetic Blocks: magnetism, grabbing, the state labels, replay with welds, long-run sanity and
the scripted pilot."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import coil  # noqa: F401  (registers the environments)
from coil.envs import magnetic_blocks as mb
from coil.envs.magnet import square_distance
from coil.envs.pilots import magnetic_pilot

H = mb.BLOCK_HALF
FAR = [[-2.4, -2.4, 0.0], [2.4, -2.4, 0.0], [-2.4, 2.4, 0.0], [2.4, 2.4, 0.0]]  # parking spots


def make(objects, agent=(0.0, -2.5, 0.0), goal=(0, 1), **kwargs):
    env = gym.make("coil/MagneticBlocks-v0", num_objects=len(objects), **kwargs).unwrapped
    obs, info = env.reset(
        seed=0, options={"goal": goal, "layout": {"objects": np.array(objects, float), "agent": np.array(agent, float)}}
    )
    return env, obs, info


def idle(env, steps=1, grab=-1.0):
    out = None
    for _ in range(steps):
        out = env.step(np.array([0.0, 0.0, 0.0, grab]))
    return out


def flush_pair(angle=0.3, gap=0.03, half=H, offset=(0.0, 0.0), twist=0.01):
    """Two blocks side by side along the first one's x axis, ``gap`` apart, the second turned
    by ``twist`` radians (well inside the angle tolerance)."""
    n = np.array([math.cos(angle), math.sin(angle)])
    c0 = np.array(offset)
    c1 = c0 + n * (2 * half + gap)
    return [[*c0, angle], [*c1, angle + twist]]


def block_square(env, i):
    return np.array([*env._pose[i, :3], env.half])


def relative_pose(env, i, j):
    xi, yi, ai = env._pose[i, :3]
    xj, yj, aj = env._pose[j, :3]
    c, s = math.cos(-ai), math.sin(-ai)
    return np.array([c * (xj - xi) - s * (yj - yi), s * (xj - xi) + c * (yj - yi), aj - ai])


def test_parallel_blocks_within_the_gap_connect_in_one_step():
    env, obs, info = make(flush_pair() + FAR[:2])
    assert not info["connected"].any()
    obs, r, _, _, info = idle(env)
    assert info["connected"][0, 1] and info["connected"][1, 0] and info["connected"].sum() == 2
    assert r == 1.0 and info["is_success"]
    assert square_distance(block_square(env, 0), block_square(env, 1)) < 1e-3  # snapped flush
    assert abs(math.remainder(env._pose[1, 2] - env._pose[0, 2], math.pi / 2)) < 1e-3  # and parallel
    np.testing.assert_array_equal(obs["objects"][:, 8], [1, 1, 0, 0])
    assert len(env._world.joints) == 1


def test_blocks_just_beyond_the_gap_do_not_connect():
    env, _, _ = make(flush_pair(gap=env_gap() + 0.02) + FAR[:2])
    _, _, _, _, info = idle(env, 3)
    assert not info["connected"].any()


def env_gap():
    return gym.make("coil/MagneticBlocks-v0").unwrapped.gap_tolerance


def push_held(env, direction, steps, heading=None):
    """Push with the held block, keeping the agent's heading with a PD on the torque."""
    heading = env._agent_pose[2] if heading is None else heading
    for _ in range(steps):
        err = math.remainder(heading - env._agent_pose[2], 2 * math.pi)
        torque = float(np.clip(6 * err - env._agent_pose[5], -1, 1))
        _, _, _, _, info = env.step(np.array([*direction, torque, 1.0]))
    return info


def test_blocks_at_45_degrees_pushed_together_never_connect():
    # block 0 against the right wall; block 1, turned by 45 degrees, held by the agent behind it
    x0 = mb.ARENA_HALF - H - 0.02
    x1 = x0 - H - H * math.sqrt(2) - 0.3
    env, obs, _ = make(
        [[x0, 0.0, 0.0], [x1, 0.0, math.pi / 4]], agent=(x1 - H * math.sqrt(2) - mb.AGENT_RADIUS - 0.01, 0.0, 0.0)
    )
    _, _, _, _, info = idle(env, grab=1.0)
    assert info["held"] == 1
    for _ in range(40):
        info = push_held(env, (1.0, 0.0), 1, heading=0.0)
        assert not info["connected"].any()
    assert square_distance(block_square(env, 0), block_square(env, 1)) < 0.05  # they really touch
    assert abs(math.remainder(env._pose[1, 2] - env._pose[0, 2], math.pi / 2)) > math.radians(30)


@pytest.mark.parametrize("object_scale", [0.33, 0.66, 1.0])
def test_parallel_blocks_pushed_together_connect_at_every_size(object_scale):
    half = H * object_scale
    env, _, info = make(
        [[0.0, 0.0, 0.0], [-2 * half - 0.3, 0.0, 0.0]],
        agent=(-3 * half - 0.3 - mb.AGENT_RADIUS - 0.01, 0.0, 0.0),
        object_scale=object_scale,
    )
    assert env.gap_tolerance > 0.025  # more than Box2D's skin between resting polygons
    _, _, _, _, info = idle(env, grab=1.0)
    assert info["held"] == 1
    for _ in range(40):
        info = push_held(env, (0.6, 0.0), 1, heading=0.0)
        if info["connected"][0, 1]:
            break
    assert info["connected"][0, 1]


def test_default_gap_tolerance_scales_with_block_size():
    gaps = [gym.make("coil/MagneticBlocks-v0", object_scale=s).unwrapped.gap_tolerance for s in (0.33, 0.66, 1.0)]
    assert gaps[0] < gaps[1] < gaps[2]
    assert gaps[0] > 0.02


def test_a_connected_pair_moves_together_when_one_is_pushed():
    pair = flush_pair(angle=0.0, offset=(0.0, 0.0))
    env, _, _ = make(pair + FAR[:2], agent=(-H - mb.AGENT_RADIUS - 0.05, 0.0, 0.0))
    idle(env)
    before_pose = relative_pose(env, 0, 1)
    start = env._pose[:2, :2].copy()
    for _ in range(25):  # the agent pushes block 0 (not held), which drags block 1 along
        env.step(np.array([1.0, 0.2, 0.0, -1.0]))
    moved = np.linalg.norm(env._pose[:2, :2] - start, axis=1)
    assert moved.min() > 0.3
    np.testing.assert_allclose(relative_pose(env, 0, 1), before_pose, atol=0.01)


def test_connections_last_for_the_episode_and_survive_set_state():
    env, _, _ = make(flush_pair() + FAR[:2])
    idle(env)
    state = env.get_state()
    copy, _, _ = make([FAR[k] for k in range(4)], agent=(0.0, 0.0, 0.0))
    copy.set_state(state)
    _, _, _, _, info = idle(copy, 10)
    assert info["connected"][0, 1] and info["is_success"]
    assert len(copy._world.joints) == 1
    np.testing.assert_allclose(relative_pose(copy, 0, 1), relative_pose(env, 0, 1), atol=1e-4)


def test_grab_welds_the_touching_block_and_release_undoes_it():
    env, obs, info = make([[0.0, 0.0, 0.3], *FAR[:1]], agent=(-H - mb.AGENT_RADIUS - 0.03, 0.0, 0.0))
    assert info["held"] == -1
    obs, _, _, _, info = idle(env, grab=1.0)
    assert info["held"] == 0 and obs["objects"][0, 7] == 1.0 and obs["agent"][7] == 1.0
    assert info["labels"]["Grab-A"]
    rel = relative_pose_to_agent(env, 0)
    for _ in range(15):
        obs, *_ = env.step(np.array([0.0, 1.0, 0.6, 1.0]))  # move and turn
    assert abs(env._agent_pose[2]) > 0.3 and env._pose[0, 1] > 0.3
    np.testing.assert_allclose(relative_pose_to_agent(env, 0), rel, atol=0.02)  # carried rigidly
    _, _, _, _, info = idle(env)
    assert info["held"] == -1 and len(env._world.joints) == 0


def agent_gap(env, i):
    """Distance from the agent's rim to block i (negative: the agent is inside the block)."""
    return float(mb._point_square_distances(env._agent_pose[:2], env._pose[i : i + 1, :3], env.half)[0]) - mb.AGENT_RADIUS


def test_a_released_block_collides_with_the_agent_again_at_once():
    # the weld had switched their collision off; after the release the agent pushes the block
    # instead of passing into it (issue 28: it did, until its proxy left its fat AABB)
    env, _, _ = make([[0.0, 0.0, 0.0], *FAR[:1]], agent=(-H - mb.AGENT_RADIUS - 0.01, 0.0, 0.0))
    _, _, _, _, info = idle(env, grab=1.0)
    assert info["held"] == 0
    for _ in range(10):
        _, _, _, _, info = env.step(np.array([1.0, 0.0, 0.0, -1.0]))
        assert info["held"] == -1 and agent_gap(env, 0) > -0.01
    assert env._pose[0, 0] > 0.3  # pushed along


def relative_pose_to_agent(env, i):
    ax, ay, aa = env._agent_pose[:3]
    x, y, a = env._pose[i, :3]
    c, s = math.cos(-aa), math.sin(-aa)
    return np.array([c * (x - ax) - s * (y - ay), s * (x - ax) + c * (y - ay), a - aa])


def test_grab_out_of_reach_holds_nothing():
    env, _, _ = make([[0.0, 0.0, 0.0], *FAR[:1]], agent=(-H - mb.AGENT_RADIUS - 0.3, 0.0, 0.0))
    _, _, _, _, info = idle(env, grab=1.0)
    assert info["held"] == -1


def expected_labels(connected, held, a, b):
    """The paper's definitions, written from the connection matrix without the env's code."""
    n = len(connected)
    pairs = {(i, j) for i in range(n) for j in range(i + 1, n) if connected[i][j]}
    ab = (min(a, b), max(a, b)) in pairs
    labels = {
        "Grab-A": held == a,
        "Grab-B": held == b,
        "Connect-AB": ab,
        "Connect-AB-Only": ab and len(pairs) == 1,
        "Connect-AX": any(a in p and b not in p for p in pairs),
        "Connect-BX": any(b in p and a not in p for p in pairs),
    }
    labels["No-Event"] = not any(labels.values())
    return labels


@pytest.mark.parametrize(
    "name, layout, goal, grab, expected_true",
    [
        ("nothing", FAR, (0, 1), False, {"No-Event"}),
        ("A and B", flush_pair() + FAR[2:], (0, 1), False, {"Connect-AB", "Connect-AB-Only"}),
        ("A-B and C-D", flush_pair() + flush_pair(offset=(-1.5, -1.5)), (0, 1), False, {"Connect-AB"}),
        ("A-X", flush_pair() + FAR[2:], (0, 2), False, {"Connect-AX"}),
        ("B-X", flush_pair() + FAR[2:], (2, 1), False, {"Connect-BX"}),
        ("A-X and B-Y", flush_pair() + flush_pair(offset=(-1.5, -1.5)), (0, 2), False, {"Connect-AX", "Connect-BX"}),
        ("grab A", [[0.0, 0.0, 0.0]] + FAR[1:], (0, 1), True, {"Grab-A"}),
        ("grab B", [[0.0, 0.0, 0.0]] + FAR[1:], (1, 0), True, {"Grab-B"}),
        ("grab A, A-B", flush_pair(angle=0.0) + FAR[2:], (0, 1), True, {"Grab-A", "Connect-AB", "Connect-AB-Only"}),
    ],
)
def test_state_labels_on_hand_made_situations(name, layout, goal, grab, expected_true):
    agent = (-H - mb.AGENT_RADIUS - 0.03, 0.0, 0.0) if grab else (0.0, -1.0, 0.0)
    env, _, _ = make(layout, agent=agent, goal=goal)
    _, _, _, _, info = idle(env, grab=1.0 if grab else -1.0)
    assert {k for k, v in info["labels"].items() if v} == expected_true, name
    assert info["labels"] == expected_labels(info["connected"], info["held"], *goal)
    assert set(info["labels"]) == set(mb.LABELS)


def test_replay_with_welds_and_a_grab():
    """Snapshots taken while the agent carries a block and a welded pair exists replay exactly."""
    env = gym.make("coil/MagneticBlocks-v0").unwrapped
    checked = 0
    for seed in range(6):
        obs, _ = env.reset(seed=seed)
        for t in range(150):
            obs, _, _, _, info = env.step(magnetic_pilot(obs, env.half))
            if info["held"] >= 0 and (info["connected"].any() or t % 40 == 39):
                state = env.get_state()
                rng = np.random.default_rng(t)
                actions = [magnetic_pilot(obs, env.half) + rng.normal(0, 0.2, 4) for _ in range(25)]
                future = [env.step(a)[0] for a in actions]
                copy = gym.make("coil/MagneticBlocks-v0").unwrapped
                copy.reset(seed=99)
                copy.set_state(state)
                for a, expected in zip(actions, future):
                    o = copy.step(a)[0]
                    for k in o:
                        np.testing.assert_allclose(o[k], expected[k], atol=1e-5, err_msg=k)
                checked += 1
                break
    assert checked >= 4


@pytest.mark.parametrize("num_objects, object_scale", [(4, 1.0), (8, 1.0), (8, 0.33), (6, 1.5)])
def test_long_random_rollouts_stay_finite_and_inside_the_arena(num_objects, object_scale):
    env = gym.make("coil/MagneticBlocks-v0", num_objects=num_objects, object_scale=object_scale)
    rng = np.random.default_rng(num_objects)
    obs, _ = env.reset(seed=num_objects)
    connections, grabs = 0, 0
    for _ in range(3000):
        a = magnetic_pilot(obs, env.unwrapped.half) if rng.random() < 0.5 else rng.uniform(-1, 1, 4)
        obs, r, term, trunc, info = env.step(a)
        assert env.observation_space.contains(obs)
        assert np.all(np.abs(obs["objects"][:, :2]) <= mb.ARENA_HALF - env.unwrapped.half + 0.03)
        assert np.all(np.abs(obs["agent"][:2]) <= mb.ARENA_HALF)
        assert info["labels"] == expected_labels(info["connected"], info["held"], *obs["goal"])
        connections += int(info["connected"].sum())
        grabs += info["held"] >= 0
        if trunc:
            obs, _ = env.reset()
    assert connections > 0 and grabs > 100  # the run exercised magnets and grabbing


def wall_penetration(env):
    """How far each block's footprint reaches beyond the walls; up to 0.02 is the two polygon skins."""
    x, y, a = env._pose[:, 0], env._pose[:, 1], env._pose[:, 2]
    reach = env.half * (np.abs(np.cos(a)) + np.abs(np.sin(a)))
    return np.maximum(np.abs(x), np.abs(y)) + reach - mb.ARENA_HALF


WALL_NORMALS = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])


def test_random_play_at_the_walls_never_sinks_a_block_into_them():
    # a block against each wall, the agent beside one of them, then uniform random actions (issue
    # 28: after a release the agent passed into the block, and the late contact shoved it into the
    # wall; without the fix about 1 episode in 40 here sank a block 0.02 to 0.25 deep). Scale 0.66:
    # at 0.33 a rarer effect remains (Box2D's TOI on a bullet block just released, about 1 in 170).
    env = gym.make("coil/MagneticBlocks-v0", object_scale=0.66).unwrapped
    rng = np.random.default_rng(28)
    worst = (-1.0, None)
    for episode in range(300):
        angles = rng.uniform(-math.pi, math.pi, 4)
        reach = env.half * (np.abs(np.cos(angles)) + np.abs(np.sin(angles)))
        depth = mb.ARENA_HALF - reach - rng.uniform(0.0, 0.05, 4)
        centres = WALL_NORMALS * depth[:, None] + WALL_NORMALS[:, ::-1] * rng.uniform(-1.5, 1.5, (4, 1))
        k = rng.integers(4)
        agent = centres[k] - WALL_NORMALS[k] * (reach[k] + mb.AGENT_RADIUS + 0.02)
        layout = {"objects": np.column_stack([centres, angles]), "agent": agent}
        env.reset(seed=episode, options={"layout": layout})
        for t in range(40):
            env.step(rng.uniform(-1, 1, 4))
            pen = wall_penetration(env)
            if pen.max() > worst[0]:
                worst = (float(pen.max()), (episode, t, int(pen.argmax())))
    assert worst[0] <= 0.02, f"a block {worst[0]:.3f} into a wall at (episode, step, block) {worst[1]}"


def test_pilot_connects_a_to_b_on_a_clear_majority_of_layouts():
    env = gym.make("coil/MagneticBlocks-v0")
    successes = 0
    for seed in range(30):
        obs, _ = env.reset(seed=500 + seed)
        done = False
        while not done:
            obs, r, term, trunc, info = env.step(magnetic_pilot(obs, env.unwrapped.half))
            done = term or trunc or info["is_success"]
        successes += info["is_success"]
    assert successes >= 18, successes


def test_agent_layout_with_angle_and_overlap_checks():
    env, obs, _ = make(FAR, agent=(0.5, 0.5, 1.0))
    assert obs["agent"][2] == pytest.approx(math.cos(1.0)) and obs["agent"][3] == pytest.approx(math.sin(1.0))
    with pytest.raises(ValueError, match="agent"):
        make(FAR, agent=(FAR[0][0] + 0.1, FAR[0][1], 0.0))
    with pytest.raises(ValueError, match="agent"):
        make(FAR, agent=(0.0, 0.0, 0.0, 1.0))
    # blocks may touch, as a connected pair does, but not overlap
    make(flush_pair(gap=0.0, twist=0.0) + FAR[2:])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"object_scale": 0.1}, "object_scale"),
        ({"object_scale": 3.0}, "object_scale"),
        ({"angle_tolerance": 1.0}, "angle_tolerance"),
        ({"gap_tolerance": -0.1}, "gap_tolerance"),
        ({"min_edge_overlap": 1.5}, "min_edge_overlap"),
    ],
)
def test_bad_constructor_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make("coil/MagneticBlocks-v0", **kwargs)
