"""Stacking Box's rules, each on a hand-made situation, its invariants under long random play,
and the scripted pilot that stacks A on B."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import coil  # noqa: F401  (registers the environments)
from coil.envs import stacking_box as sb
from coil.envs.pilots import stacking_pilot

H = sb.BOX_HALF
STEP = sb.MAX_SPEED * sb.DT  # cursor travel per step at full speed


def make(layout, agent, goal=(0, 1)):
    env = gym.make("coil/StackingBox-v1", num_objects=len(layout)).unwrapped
    obs, info = env.reset(
        seed=0, options={"goal": goal, "layout": {"objects": np.array(layout, float), "agent": np.array(agent, float)}}
    )
    return env, obs, info


def act(vx=0.0, vy=0.0, grab=-1.0):
    return np.array([vx, vy, grab], dtype=np.float32)


def fly_to(env, xy, grab=-1.0, max_steps=60):
    """Move the cursor to ``xy`` (without overshooting) and return the last observation."""
    for _ in range(max_steps):
        obs = env._observation()
        d = np.asarray(xy) - obs["agent"][:2]
        if np.abs(d).max() < 1e-4:
            return obs
        env.step(act(*np.clip(d / STEP, -1, 1), grab))
    raise AssertionError("cursor never arrived")


def carry(env, i, target, max_steps=100):
    """Grab box i (flying to it first) and move it straight at the centre of box ``target``."""
    info = None
    for _ in range(max_steps):
        obs = env._observation()
        xy, agent = obs["objects"][:, :2], obs["agent"]
        if obs["objects"][i, 5] < 0.5:
            d = xy[i] - agent[:2]
            grab = 1.0 if np.abs(d).max() < 0.5 * STEP else -1.0
        else:
            d, grab = xy[target] - xy[i], 1.0
        v = d / max(np.linalg.norm(d), 1e-9) * min(1.0, np.linalg.norm(d) / STEP)
        obs, r, _, _, info = env.step(act(*v, grab))
        if info["support"][i] >= 0 and info["held"] == -1:
            return obs, info
    raise AssertionError("box was never placed")


def test_grab_picks_the_box_under_the_cursor_and_it_moves_with_the_cursor():
    env, obs, _ = make([[0.0, 0.0], [2.0, 2.0]], agent=[0.1, -0.1])
    obs, _, _, _, info = env.step(act(grab=1.0))
    assert info["held"] == 0 and obs["objects"][0, 5] == 1.0 and obs["agent"][2] == 1.0
    offset = obs["objects"][0, :2] - obs["agent"][:2]
    for _ in range(5):
        obs, *_ = env.step(act(0.5, 0.3, 1.0))
    np.testing.assert_allclose(obs["objects"][0, :2] - obs["agent"][:2], offset, atol=1e-6)
    np.testing.assert_allclose(obs["agent"][:2], [0.1 + 5 * 0.5 * STEP, -0.1 + 5 * 0.3 * STEP], atol=1e-5)


@pytest.mark.parametrize(
    "agent, held_v1, held_v0",
    [
        ([0.44, 0.0], 0, -1),  # 0.09 beside the footprint's edge: the disc overlaps it, the point does not
        ([0.42, 0.42], 0, -1),  # 0.099 from its corner
        ([0.44, 0.44], -1, -1),  # 0.127 from its corner: out of reach
        ([0.46, 0.0], -1, -1),  # 0.11 beside the edge
        ([0.30, 0.20], 0, 0),  # over the box
    ],
)
def test_v1_grabs_a_box_the_cursors_disc_overlaps_and_v0_only_one_under_its_centre(agent, held_v1, held_v0):
    for env_class, held in ((sb.StackingBoxEnv, held_v1), (sb.StackingBoxV0Env, held_v0)):
        env = env_class(num_objects=2)
        env.reset(seed=0, options={"goal": (0, 1), "layout": {"objects": np.array([[0.0, 0.0], [2.0, 2.0]]), "agent": np.array(agent)}})
        _, _, _, _, info = env.step(act(grab=1.0))
        assert info["held"] == held, env_class.__name__


def test_a_box_grabbed_at_the_edge_of_reach_snapshots_and_replays():
    env, _, _ = make([[0.0, 0.0], [2.0, 2.0]], agent=[0.42, 0.42])
    env.step(act(grab=1.0))
    state = env.get_state()
    fresh = gym.make("coil/StackingBox-v1", num_objects=2).unwrapped
    fresh.set_state(state)
    for _ in range(3):
        a, b = env.step(act(-0.5, 0.2, 1.0))[0], fresh.step(act(-0.5, 0.2, 1.0))[0]
        np.testing.assert_array_equal(a["objects"], b["objects"])


@pytest.mark.parametrize("x, nearer", [(0.36, 0), (0.40, 1)])
def test_of_two_level_boxes_within_reach_the_grab_takes_the_one_whose_centre_is_nearer(x, nearer):
    env, _, _ = make([[0.0, 0.0], [0.75, 0.0]], agent=[x, 0.0])
    _, _, _, _, info = env.step(act(grab=1.0))
    assert info["held"] == nearer


def test_a_snapshot_whose_held_box_is_out_of_reach_is_refused():
    env, _, _ = make([[0.0, 0.0], [2.0, 2.0]], agent=[0.42, 0.42])
    env.step(act(grab=1.0))
    state = env.get_state()
    state["held_offset"] = (-0.449, -0.449)  # each axis within half + 0.1, the corner 0.14 away
    with pytest.raises(ValueError, match="held_offset"):
        env.set_state(state)


def test_stacking_box_v0_is_still_registered_and_gymnasium_says_it_is_out_of_date():
    with pytest.warns(DeprecationWarning, match="out of date"):
        env = gym.make("coil/StackingBox-v0", num_objects=2)
    assert type(env.unwrapped) is sb.StackingBoxV0Env and env.unwrapped.grab_radius == 0.0


def test_grab_over_empty_floor_holds_nothing():
    env, obs, _ = make([[0.0, 0.0], [2.0, 2.0]], agent=[-2.0, 2.0])
    _, _, _, _, info = env.step(act(grab=1.0))
    assert info["held"] == -1


def test_cursor_passes_through_boxes_without_moving_them():
    env, obs, _ = make([[0.0, 0.0], [2.0, 2.0]], agent=[-1.5, 0.0])
    before = obs["objects"].copy()
    for _ in range(15):
        obs, *_ = env.step(act(1.0, 0.0, -1.0))
    assert obs["agent"][0] == pytest.approx(-1.5 + 15 * STEP, abs=1e-4)
    np.testing.assert_array_equal(obs["objects"], before)


def test_cursor_is_stopped_by_the_walls():
    env, obs, _ = make([[0.0, 0.0], [2.0, 2.0]], agent=[2.5, 0.0])
    for _ in range(20):
        obs, *_ = env.step(act(1.0, 0.0))
    assert sb.ARENA_HALF - 2 * sb.AGENT_RADIUS < obs["agent"][0] <= sb.ARENA_HALF


def test_a_cursor_carrying_a_box_stops_where_the_box_meets_the_wall():
    """The held box stays inside, keeps its grab offset (its position tells where it is held) and
    reports the velocity of the motion that happened: 0 while pushed against the wall."""
    env, obs, _ = make([[2.0, 0.0], [-2.0, 0.0]], agent=[1.8, 0.1])
    obs, *_ = env.step(act(grab=1.0))
    offset = obs["objects"][0, :2] - obs["agent"][:2]
    lim = sb.ARENA_HALF - sb.BOX_HALF
    xs = []
    for _ in range(6):
        before = obs["objects"][0, 0]
        obs, *_ = env.step(act(1.0, 0.0, 1.0))
        np.testing.assert_allclose(obs["objects"][0, :2] - obs["agent"][:2], offset, atol=1e-5)
        assert obs["objects"][0, 3] == pytest.approx((obs["objects"][0, 0] - before) / sb.DT, abs=1e-3)
        xs.append(obs["objects"][0, 0])
    assert xs[-1] == pytest.approx(lim, abs=1e-5) and obs["objects"][0, 3] == 0.0
    obs, *_ = env.step(act(-1.0, 0.0, 1.0))  # and it comes back at once
    assert obs["objects"][0, 0] == pytest.approx(lim - STEP, abs=1e-4)


def test_held_box_moved_against_another_lands_on_top_in_that_transition():
    env, obs, _ = make([[0.0, 0.0], [1.2, 0.0]], agent=[0.0, 0.0])
    env.step(act(grab=1.0))
    steps = 0
    while True:
        prev = obs
        obs, r, _, _, info = env.step(act(1.0, 0.0, 1.0))
        steps += 1
        if info["support"][0] >= 0:
            break
    # the step before, the footprints were still apart; in this step box 0 went on top of box 1
    assert abs(prev["objects"][0, 0] - prev["objects"][1, 0]) >= 2 * H
    assert info["support"].tolist() == [1, -1] and info["held"] == -1
    np.testing.assert_array_equal(obs["objects"][:, 2], [1, 0])
    np.testing.assert_allclose(obs["objects"][0, :2], obs["objects"][1, :2])
    assert r == 1.0 and info["is_success"]
    assert steps == int(np.ceil((1.2 - 2 * H) / STEP + 1e-9))


def test_reward_only_for_a_on_b_not_b_on_a():
    env, obs, _ = make([[0.0, 0.0], [1.2, 0.0]], agent=[0.0, 0.0], goal=(1, 0))
    _, info = carry(env, 0, 1)
    obs, r, _, _, info = env.step(act())
    assert info["support"][0] == 1 and r == 0.0 and not info["is_success"]


def test_held_box_lands_on_top_of_the_whole_stack():
    env, obs, _ = make([[0.0, 0.0], [1.5, 0.0], [-1.5, 0.0]], agent=[0.0, 0.0])
    carry(env, 0, 1)  # 0 on 1
    env.step(act())
    obs, info = carry(env, 2, 1)  # 2 against the stack's bottom box lands on top of 0
    assert info["support"].tolist() == [1, -1, 0]
    np.testing.assert_array_equal(obs["objects"][:, 2], [1, 0, 2])


def test_grab_takes_the_topmost_box_and_sliding_off_drops_it_a_level():
    env, obs, _ = make([[0.0, 0.0], [1.5, 0.0]], agent=[0.0, 0.0])
    obs, _ = carry(env, 0, 1)
    fly_to(env, obs["objects"][1, :2])
    obs, _, _, _, info = env.step(act(grab=1.0))  # cursor over the stack: grabs the top box
    assert info["held"] == 0
    assert info["support"][0] == 1  # still resting on box 1 until moved off it
    for _ in range(30):
        obs, r, _, _, info = env.step(act(0.0, 1.0, 1.0))
        if info["support"][0] < 0:
            break
    assert info["support"][0] == -1 and obs["objects"][0, 2] == 0  # slid off: level 0, carried
    assert abs(obs["objects"][0, 1] - obs["objects"][1, 1]) >= 2 * H
    obs, _, _, _, info = env.step(act())  # released on the floor
    assert info["held"] == -1 and info["support"][0] == -1
    assert env._boxes[0].fixtures[0].filterData.maskBits == sb.BOX_MASK  # simulated again


def test_released_over_its_support_settles_back_on_it():
    env, obs, _ = make([[0.0, 0.0], [1.5, 0.0]], agent=[0.0, 0.0])
    obs, _ = carry(env, 0, 1)
    fly_to(env, obs["objects"][1, :2])
    env.step(act(grab=1.0))
    env.step(act(0.0, 0.5, 1.0))  # slide a little, still over box 1
    obs, _, _, _, info = env.step(act())
    assert info["support"][0] == 1 and info["held"] == -1
    np.testing.assert_allclose(obs["objects"][0, :2], obs["objects"][1, :2])


def test_released_box_slides_and_pushes_a_stack_that_moves_with_its_bottom():
    env, obs, _ = make([[0.0, 0.0], [1.5, 0.0], [-1.2, 0.0]], agent=[0.0, 0.0])
    carry(env, 0, 1)  # stack: 0 on 1 at x = 1.5
    env.step(act())
    # carry box 2 (at x = -1.2) to just left of the stack's bottom box and throw it to the right
    fly_to(env, [-1.2, 0.0])
    env.step(act(grab=1.0))
    obs, *_ = env.step(act(0.0, 0.0, 1.0))
    x_bottom_before = obs["objects"][1, 0]
    while obs["objects"][2, 0] < 1.5 - 2 * H - 0.25:
        obs, *_ = env.step(act(1.0, 0.0, 1.0))
    obs, _, _, _, info = env.step(act(1.0, 0.0, -1.0))  # let go at full speed
    assert info["held"] == -1 and info["support"][2] == -1 and obs["objects"][2, 3] > 1.0
    for _ in range(20):
        obs, _, _, _, info = env.step(act())
    assert obs["objects"][1, 0] > x_bottom_before + 0.05  # the bottom box was pushed
    np.testing.assert_allclose(obs["objects"][0, :2], obs["objects"][1, :2])  # and the top rode along
    assert info["support"].tolist()[:2] == [1, -1]
    assert obs["objects"][2, 0] < obs["objects"][1, 0] - 2 * H + 0.05  # boxes push, never pass


def test_replay_from_a_snapshot_taken_mid_push():
    """Restoring while boxes are in contact and moving (the hardest case for Box2D replay)."""
    layout = [[-0.5, 0.0], [0.215, 0.0], [-2.0, 0.0]]  # boxes 0 and 1 nearly touching
    for wait in range(1, 10):
        env, _, _ = make(layout, agent=[-2.0, 0.0])
        env.step(act(grab=1.0))
        for _ in range(4):
            env.step(act(1.0, 0.0, 1.0))
        env.step(act(1.0, 0.0, -1.0))  # box 2 thrown into box 0, which pushes box 1
        for _ in range(wait):
            env.step(act())
        state = env.get_state()
        future = [env.step(act(0.3, 0.2, -1.0))[0] for _ in range(15)]
        copy, _, _ = make([[1.0, 1.0], [-1.0, -1.0], [2.0, 2.0]], agent=[0.0, 0.0])
        copy.set_state(state)
        for expected in future:
            np.testing.assert_allclose(copy.step(act(0.3, 0.2, -1.0))[0]["objects"], expected["objects"], atol=1e-5)
    assert expected["objects"][1, 0] > 0.215 + 0.05  # box 1 was really pushed


def test_goal_and_layout_options_are_used():
    env, obs, info = make([[0.0, 0.0], [1.0, 1.0], [-1.0, -1.0]], agent=[0.5, 0.5], goal=(2, 0))
    np.testing.assert_array_equal(obs["goal"], [2, 0])
    np.testing.assert_allclose(obs["objects"][:, :2], [[0, 0], [1, 1], [-1, -1]])
    np.testing.assert_allclose(obs["agent"], [0.5, 0.5, 0.0])
    assert info["support"].tolist() == [-1, -1, -1] and info["held"] == -1 and not info["is_success"]


def check_invariants(env, obs, info):
    n = env.num_objects
    objects, support = obs["objects"], info["support"]
    assert np.all(np.isfinite(objects)) and env.observation_space.contains(obs)
    # support is a forest of chains: no cycles, at most one box on any box, levels = chain length
    for i in range(n):
        seen, s, level = set(), support[i], 0
        while s >= 0:
            assert s not in seen and s != i
            seen.add(s)
            s, level = support[s], level + 1
        assert objects[i, 2] == level
    on = support[support >= 0]
    assert len(on) == len(set(on.tolist()))
    held = info["held"]
    assert held == -1 or (objects[held, 5] == 1 and not np.any(support == held))
    assert objects[:, 5].sum() == (held >= 0)
    # a resting box sits exactly on its support; a held one still overlaps it
    for i in np.flatnonzero(support >= 0):
        d = np.abs(objects[i, :2] - objects[support[i], :2])
        if i == held:
            assert np.all(d < 2 * env.half)
        else:
            np.testing.assert_allclose(d, 0.0, atol=1e-6)
    # floor boxes do not overlap each other beyond Box2D's skin and slop
    floor = [i for i in range(n) if support[i] < 0 and i != held]
    for a in floor:
        for b in floor:
            if a < b:
                assert np.abs(objects[a, :2] - objects[b, :2]).max() > 2 * env.half - 0.02
    assert np.all(np.abs(objects[:, :2]) <= sb.ARENA_HALF - env.half + 0.02)
    assert info["is_success"] == (support[obs["goal"][0]] == obs["goal"][1])


@pytest.mark.parametrize("num_objects, object_scale", [(3, 1.0), (8, 1.0), (6, 1.5), (4, 0.5)])
def test_invariants_hold_under_long_random_play(num_objects, object_scale):
    env = gym.make("coil/StackingBox-v1", num_objects=num_objects, object_scale=object_scale)
    rng = np.random.default_rng(num_objects)
    obs, info = env.reset(seed=num_objects)
    stacked = 0
    for t in range(3000):
        # mostly the pilot towards a goal, sometimes random, so stacks grow, topple and slide
        a = stacking_pilot(obs) if rng.random() < 0.6 else rng.uniform(-1, 1, 3)
        obs, r, term, trunc, info = env.step(a)
        check_invariants(env.unwrapped, obs, info)
        stacked += int((info["support"] >= 0).sum())
        if trunc:
            obs, info = env.reset()
    assert stacked > 100  # the run really exercised stacking


@pytest.mark.parametrize("num_objects", [2, 4, 8])
def test_pilot_stacks_a_on_b_from_random_layouts(num_objects):
    env = gym.make("coil/StackingBox-v1", num_objects=num_objects)
    successes = 0
    for seed in range(40):
        obs, _ = env.reset(seed=1000 + seed)
        for _ in range(100):
            obs, r, term, trunc, info = env.step(stacking_pilot(obs))
        successes += info["is_success"]
    assert successes >= 38


@pytest.mark.parametrize("object_scale", [0.25, 1.0, 1.5])
def test_object_scale_scales_the_boxes(object_scale):
    env = gym.make("coil/StackingBox-v1", object_scale=object_scale).unwrapped
    env.reset(seed=0)
    assert env.half == pytest.approx(sb.BOX_HALF * object_scale)
    vertices = env._boxes[0].fixtures[0].shape.vertices
    assert np.ptp(np.array(vertices)[:, 0]) == pytest.approx(2 * env.half, rel=1e-5)


@pytest.mark.parametrize("object_scale", [0.0, 0.2, 3.0, float("nan")])
def test_bad_object_scale(object_scale):
    with pytest.raises(ValueError, match="object_scale"):
        gym.make("coil/StackingBox-v1", object_scale=object_scale)


def test_a_snapshot_with_a_stack_restores_into_a_fresh_env():
    env, obs, _ = make([[0.0, 0.0], [1.2, 0.0]], agent=[0.0, 0.0])
    carry(env, 0, 1)
    state = env.get_state()
    fresh = gym.make("coil/StackingBox-v1", num_objects=2).unwrapped
    fresh.set_state(state)  # never reset: set_state alone must build the world
    for _ in range(3):
        a = act(0.4, 0.1, 1.0)
        np.testing.assert_allclose(fresh.step(a)[0]["objects"], env.step(a)[0]["objects"], atol=1e-6)
    assert fresh._support[0] == 1 and fresh._boxes[0].fixtures[0].filterData.maskBits == 0  # lifted: collides with nothing


def test_labels_follow_a_stacking_of_a_on_b_step_by_step():
    env, obs, info = make([[-1.0, 0.0], [1.0, 0.0], [0.0, 2.0]], agent=[-1.0, 0.0], goal=(0, 1))
    assert {k for k, v in info["labels"].items() if v} == {"No-Event"}
    env.step(act(grab=1.0))
    obs, _, _, _, info = env.step(act(grab=1.0))
    assert {k for k, v in info["labels"].items() if v} == {"Grab-A"}
    _, info = carry(env, 0, 1)  # the placing step
    assert {k for k, v in info["labels"].items() if v} == {"Place-AB", "Stack-AB"}
    _, _, _, _, info = env.step(act())
    assert {k for k, v in info["labels"].items() if v} == {"Stack-AB"}  # resting: no longer the onset
    fly_to(env, env._xy[1])
    _, _, _, _, info = env.step(act(grab=1.0))
    assert {k for k, v in info["labels"].items() if v} == {"Grab-A", "Stack-AB"}  # still resting on B
    env.step(act())
    _, info = carry(env, 2, 1)  # C lands on the stack: on A, not directly on B
    assert {k for k, v in info["labels"].items() if v} == {"Stack-AB"}
    env2, _, _ = make([[-1.0, 0.0], [1.0, 0.0], [0.0, 2.0]], agent=[1.0, 0.0], goal=(0, 1))
    _, info = carry(env2, 1, 2)  # B on C
    assert {k for k, v in info["labels"].items() if v} == {"No-Event"}
    _, info = carry(env2, 0, 2)  # A onto the stack C-B: directly on B
    assert info["labels"]["Place-AB"] and info["labels"]["Stack-AB"]


def test_labels_agree_with_support_and_held_under_long_random_play():
    env = gym.make("coil/StackingBox-v1", num_objects=4)
    assert set(env.unwrapped.LABELS) == set(sb.LABELS) and sb.LABELS[0] == "No-Event"
    rng = np.random.default_rng(7)
    obs, info = env.reset(seed=7)
    counts = dict.fromkeys(sb.LABELS, 0)
    for t in range(4000):
        before = info["is_success"]
        if t % 50 == 0:  # the pilot stacks pairs other than the goal's too
            pilot_goal = rng.permutation(4)[:2]
        a = stacking_pilot({**obs, "goal": pilot_goal}) if rng.random() < 0.7 else rng.uniform(-1, 1, 3)
        obs, _, _, trunc, info = env.step(a)
        ga, gb = (int(g) for g in obs["goal"])
        support, held, labels = info["support"], info["held"], info["labels"]
        expected = {
            "Grab-A": held == ga,
            "Grab-B": held == gb,
            "Place-AB": info["is_success"] and not before,
            "Stack-AB": support[ga] == gb,
            "Stack-AX": support[ga] not in (-1, gb),
            "Stack-XB": any(support[j] == gb for j in range(4) if j != ga),
        }
        expected["No-Event"] = not any(expected.values())
        assert labels == expected
        for k, v in labels.items():
            counts[k] += v
        if trunc:
            obs, info = env.reset()
    assert min(counts.values()) > 0, counts  # every label was seen


def test_a_long_lived_env_replays_boxes_pressed_together_exactly():
    """Box2D orders the contacts it makes by the bodies' broad-phase proxy ids. An env restored
    into many times (as the simulator oracle's scratch env is) lifted and dropped its boxes in
    another order than the live one, so the ids, and the order the solver visits three boxes
    pressed together, differed: the fuzz found a replay 0.005 off. Lifted boxes now keep their
    bodies, colliding with nothing, and every step rebuilds the contacts."""
    env, _, _ = make([[-0.8, 0.0], [0.0, 0.0], [0.705, 0.02]], agent=[-0.8, 0.0])
    replay = gym.make("coil/StackingBox-v1", num_objects=3).unwrapped
    start = env.get_state()
    for i in (2, 1, 0, 2):  # restore snapshots that hold each box in turn
        replay.set_state({**start, "held": i, "held_offset": (0.0, 0.0), "agent_xy": tuple(start["xy"][i])})
    env.step(act(grab=1.0))  # lift box 0
    env.step(act(1.0, 0.05, -1.0))  # and throw it at box 1, which rests against box 2
    for _ in range(12):
        replay.set_state(env.get_state())
        a = act(0.3, -0.2)
        np.testing.assert_array_equal(replay.step(a)[0]["objects"], env.step(a)[0]["objects"])
    assert env._xy[2, 0] > 0.705 + 0.05  # the push went down the row
