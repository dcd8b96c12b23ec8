"""The replay buffer: ring order, dtypes and shapes, counterfactual samples, memory."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import coil  # noqa: F401
from coil.buffer import CHANGE_QUANTILE, Batch, ReplayBuffer, largest_changes, relabel_goals
from coil.config import BufferConfig


def fake_obs(t: int, n: int = 3, d: int = 4, da: int = 2) -> dict:
    """An observation whose every value encodes the step t, so rows can be traced."""
    objects = np.arange(n * d, dtype=np.float32).reshape(n, d) + 1000 * t
    return {"objects": objects, "agent": np.full(da, t, np.float32), "goal": np.array([t % n, (t + 1) % n])}


def filled(capacity: int, steps: int, **config) -> ReplayBuffer:
    buf = ReplayBuffer(3, 4, 2, 2, BufferConfig(capacity=capacity, **config), extras={"labels": ((7,), np.bool_)})
    for t in range(steps):
        buf.add(fake_obs(t), np.array([t, -t], np.float32), float(t), fake_obs(t + 1), t % 10 == 9, {"labels": np.arange(7) == t % 7})
    return buf


def test_ring_buffer_overwrites_the_oldest_first():
    buf = filled(capacity=5, steps=12)
    assert len(buf) == 5 and buf.pos == 12 % 5
    assert sorted(buf.reward.tolist()) == [7.0, 8.0, 9.0, 10.0, 11.0]
    for i in range(5):
        t = int(buf.reward[i])
        np.testing.assert_array_equal(buf.objects[i], fake_obs(t)["objects"])
        np.testing.assert_array_equal(buf.next_objects[i], fake_obs(t + 1)["objects"])
        np.testing.assert_array_equal(buf.action[i], [t, -t])
        assert buf.done[i] == float(t % 10 == 9)
        np.testing.assert_array_equal(buf.extras["labels"][i], np.arange(7) == t % 7)


def test_batches_are_named_tensors_of_the_right_shapes_and_types():
    buf = filled(capacity=50, steps=30)
    batch = buf.sample(16, np.random.default_rng(0))
    assert isinstance(batch, Batch)
    assert batch.objects.shape == (16, 3, 4) and batch.objects.dtype == torch.float32
    assert batch.next_objects.shape == (16, 3, 4)
    assert batch.agent.shape == (16, 2) and batch.goal.shape == (16, 2) and batch.goal.dtype == torch.int64
    assert batch.action.shape == (16, 2) and batch.reward.shape == (16,) and batch.done.shape == (16,)
    assert batch.extras["labels"].shape == (16, 7) and batch.extras["labels"].dtype == torch.bool
    # rows stay consistent: reward t goes with objects of step t and next objects of step t + 1
    t = batch.reward.long()
    torch.testing.assert_close(batch.objects[:, 0, 0], (1000 * t).float())
    torch.testing.assert_close(batch.next_objects[:, 0, 0], (1000 * (t + 1)).float())


def test_counterfactual_states_come_from_stored_object_rows_only():
    buf = filled(capacity=8, steps=20)  # only steps 12..19 remain
    stored = {tuple(row) for row in buf.objects[: len(buf)].reshape(-1, 4).tolist()}
    o_b = torch.zeros(64, 4)
    cf = buf.counterfactual(o_b, k=5, rng=np.random.default_rng(1))
    assert cf.shape == (64, 5, 4)
    rows = {tuple(r) for r in cf.reshape(-1, 4).tolist()}
    assert rows <= stored
    assert len(rows) > 10  # and they are spread over many of them


def test_counterfactual_b_is_a_free_object_and_a_held_b_keeps_its_state():
    buf = ReplayBuffer(3, 4, 2, 2, BufferConfig(capacity=50), object_columns=("x", "y", "z", "held"))
    for t in range(30):
        obs = fake_obs(t)
        obs["objects"][:, 3] = [1.0, 0.0, 0.0]  # object 0 is held in every stored state
        buf.add(obs, np.zeros(2, np.float32), 0.0, obs, False)
    o_b = torch.tensor([[5.0, 6.0, 7.0, 1.0], [5.0, 6.0, 7.0, 0.0]])  # a held B, a free one
    cf = buf.counterfactual(o_b, k=40, rng=np.random.default_rng(0))
    torch.testing.assert_close(cf[0], o_b[0].expand(40, 4))  # held: not moved
    assert (cf[1, :, 3] == 0).all() and len({tuple(r) for r in cf[1].tolist()}) > 10  # elsewhere, free
    buf.config = BufferConfig(capacity=50, move_held=True)  # the paper's plain sampling moves it too
    cf = buf.counterfactual(o_b, k=40, rng=np.random.default_rng(0))
    assert (cf[0, :, 3] == 0).all() and len({tuple(r) for r in cf[0].tolist()}) > 10


def test_gaussian_intervention_perturbs_o_b():
    buf = filled(capacity=8, steps=8, intervention="gaussian", noise_std=0.5)
    o_b = torch.arange(40, dtype=torch.float32).reshape(10, 4)
    cf = buf.counterfactual(o_b, k=200, rng=np.random.default_rng(0))
    assert cf.shape == (10, 200, 4)
    noise = cf - o_b[:, None]
    assert abs(noise.mean().item()) < 0.02 and noise.std().item() == pytest.approx(0.5, rel=0.05)


def test_relabelled_goals_are_uniform_over_ordered_pairs_and_leave_the_rest_of_the_row():
    buf = filled(capacity=50, steps=30)
    kept = buf.sample(4000, np.random.default_rng(3))
    batch = buf.sample(4000, np.random.default_rng(3), relabel=0.5)  # same rows: same stream
    torch.testing.assert_close(batch.objects, kept.objects)
    torch.testing.assert_close(batch.reward, kept.reward)
    goal = batch.goal.numpy()
    assert (goal[:, 0] != goal[:, 1]).all()
    # rows keep their goal unless relabelled; a relabelled row gets each of the 6 pairs equally
    # often, its old one included: 0.5 * 5/6 of the rows change
    changed = (goal != kept.goal.numpy()).any(1).mean()
    assert changed == pytest.approx(0.5 * 5 / 6, abs=0.03)
    every = relabel_goals(np.zeros((6000, 2), np.int64), 1.0, 3, np.random.default_rng(4))
    pairs, counts = np.unique(every, axis=0, return_counts=True)
    assert pairs.tolist() == [[0, 1], [0, 2], [1, 0], [1, 2], [2, 0], [2, 1]]
    assert counts.min() > 900 and counts.max() < 1100  # 1000 each, within 3 standard deviations


def held_episodes(steps: int, seed: int):
    """Transitions (obs, next_obs, terminated, step) of episodes of random lengths whose next states
    hold a random object (or none) at random, each state unique; with the episode of each step."""
    rng = np.random.default_rng(seed)
    columns = ("x", "y", "z", "held")
    rows, episode, state, t = [], [], None, 0
    while len(rows) < steps:
        length, ep, t = int(rng.integers(1, 12)), len(set(episode)), t + 1  # a reset: a new state
        state = fake_obs(t)
        state["objects"][:, 3] = 0.0
        for i in range(length):
            t += 1
            nxt = fake_obs(t)
            nxt["objects"][:, :3] = rng.normal(size=(3, 3))  # x, y, z: the partner is the nearest box
            nxt["objects"][:, 3] = 0.0
            if rng.random() < 0.3:
                nxt["objects"][rng.integers(0, 3), 3] = 1.0
            rows.append((state, nxt, i == length - 1 and rng.random() < 0.5, len(rows)))
            episode.append(ep)
            state = nxt
    return columns, rows[:steps], episode[:steps]


def held_buffer(steps: int, seed: int, capacity: int = 1000, **config):
    """A buffer of :func:`held_episodes` (each row's reward is its step), with those episodes."""
    columns, rows, episode = held_episodes(steps, seed)
    buf = ReplayBuffer(3, 4, 2, 2, BufferConfig(capacity=capacity, **config), object_columns=columns)
    for obs, nxt, terminated, step in rows:
        buf.add(obs, np.zeros(2, np.float32), float(step), nxt, terminated)
    return buf, rows, episode


@pytest.mark.parametrize("capacity", [500, 137])  # 137: the ring has wrapped, oldest rows overwritten
def test_next_held_is_the_next_object_held_in_the_same_episode(capacity):
    buf, rows, episode = held_buffer(300, seed=capacity, capacity=capacity)
    got = buf.hindsight()[:, 0]
    stored = buf.reward[: len(buf)].astype(int)  # the step each row holds
    for row, step in enumerate(stored):  # the box held now, else a plain forward scan of the same episode
        flags = rows[step][0]["objects"][:, 3]
        expected = int(flags.argmax()) if flags.any() else -1
        for later in range(step, len(rows)) if expected < 0 else ():
            if episode[later] != episode[step]:
                break
            flags = rows[later][1]["objects"][:, 3]
            if flags.any():
                expected = int(flags.argmax())
                break
        assert got[row] == expected, (row, step)
    assert (got >= 0).mean() > 0.3  # the check above is not all -1
    if capacity > len(rows):  # rows added after the cached computation read -1 until the next one
        buf.add(rows[-1][1], np.zeros(2, np.float32), -1.0, fake_obs(10_000), False)
        assert len(buf.hindsight()[:, 0]) == len(buf) and buf.hindsight()[:, 0][-1] == -1


def test_all_transitions_holds_every_stored_row_once_with_its_own_goal():
    buf, _, _ = held_buffer(300, seed=3, capacity=137)  # wrapped: 137 rows, the 163 oldest overwritten
    batch = buf.all_transitions()
    assert sorted(batch.reward.numpy().astype(int)) == list(range(163, 300))  # each row's reward is its step
    assert (batch.goal.numpy() == buf.goal[: len(buf)]).all()


def test_rows_the_ring_overwrites_after_a_cached_computation_are_not_described_by_it():
    """Once the ring has wrapped, a row written after the cached hindsight goals and change pool
    holds another transition than the one they describe: it reads -1 and leaves the pool, as a new
    row does, until the next computation (1,000 rows later)."""
    buf, rows, _ = held_buffer(300, seed=7, capacity=137)
    before, pool_before = buf.hindsight().copy(), buf.change_pool().copy()
    assert (before[:, 0] >= 0).any() and len(pool_before)
    overwritten = np.array([(buf.pos + k) % buf.capacity for k in range(40)])
    for obs, nxt, terminated, step in rows[:40]:
        buf.add(obs, np.zeros(2, np.float32), float(step), nxt, terminated)
    after = buf.hindsight()
    kept = np.setdiff1d(np.arange(len(buf)), overwritten)
    assert (after[overwritten] == -1).all() and (after[kept] == before[kept]).all()
    assert (buf.hindsight(overwritten) == -1).all() and (buf.hindsight(kept) == before[kept]).all()
    pool = buf.change_pool()
    assert not np.isin(pool[:, 0], overwritten).any()
    assert len(pool) == np.isin(pool_before[:, 0], kept).sum()


@pytest.mark.parametrize("capacity", [500, 137])
def test_hindsight_partner_is_nearest_to_a_where_it_is_next_let_go(capacity):
    buf, rows, episode = held_buffer(300, seed=capacity + 1, capacity=capacity)
    got = buf.hindsight()

    def held(o):
        flags = o["objects"][:, 3]
        return int(flags.argmax()) if flags.any() else -1

    for row, step in enumerate(buf.reward[: len(buf)].astype(int)):
        later = [s for s in range(step, len(rows)) if episode[s] == episode[step]]
        grabs = [s for s in later if held(rows[s][1]) >= 0]
        a = held(rows[step][0]) if held(rows[step][0]) >= 0 else held(rows[grabs[0]][1]) if grabs else -1
        expected = -1
        for s in later:  # the first step from here that holds A and ends without it
            if a >= 0 and held(rows[s][0]) == a and held(rows[s][1]) != a:
                xy = rows[s][1]["objects"][:, :3]
                d = ((xy - xy[a]) ** 2).sum(1)
                d[a] = np.inf
                expected = int(d.argmin())
                break
        assert got[row].tolist() == [a, expected], (row, step)
    assert (got[:, 1] >= 0).mean() > 0.2


def test_relabelling_with_partners_makes_the_partner_b():
    buf, rows, _ = held_buffer(400, seed=6)
    batch = buf.sample(4000, np.random.default_rng(0), relabel=1.0)
    hindsight = buf.hindsight()[batch.reward.numpy().astype(int)]
    goal = batch.goal.numpy()
    both = (hindsight >= 0).all(1)
    np.testing.assert_array_equal(goal[both], hindsight[both])
    assert both.mean() > 0.2 and (goal[:, 0] != goal[:, 1]).all()


def test_hindsight_goals_of_stacking_box_name_the_box_the_next_held_one_lands_on():
    """On the env's own episodes (a noisy pilot), the hindsight B of a row is the box on which its
    A lands when next let go, by the env's own bookkeeping (``info["support"]``)."""
    from coil.buffer import object_columns
    from coil.envs.pilots import pilot_for

    env = gym.make("coil/StackingBox-v1", num_objects=3)
    buf = ReplayBuffer.for_spaces(env.observation_space, env.action_space, BufferConfig(capacity=3000), object_columns=object_columns(env))
    pilot, rng = pilot_for(env), np.random.default_rng(0)
    obs, info = env.reset(seed=0)
    landed = []  # per step: (held box before, held box after, support after)
    for _ in range(3000):
        action = np.clip(pilot(obs) + rng.normal(0, 0.3, 3), -1, 1).astype(np.float32)
        next_obs, _, terminated, truncated, next_info = env.step(action)
        buf.add(obs, action, 0.0, next_obs, terminated)
        landed.append((info["held"], next_info["held"], next_info["support"].copy(), truncated or terminated))
        obs, info = (env.reset()[0], {"held": -1}) if terminated or truncated else (next_obs, next_info)
    hindsight = buf.hindsight()
    checked = 0
    for row in range(len(buf)):
        a = hindsight[row, 0]
        for step in range(row, len(buf)):  # A's next release in this episode
            before, after, support, end = landed[step]
            if before == a and after != a:
                if support[a] >= 0:  # it landed on a box: that box is B
                    assert hindsight[row, 1] == support[a], row
                    checked += 1
                break
            if end:
                break
    assert checked > 100


def test_relabelling_to_the_next_held_object_makes_it_a():
    buf, rows, _ = held_buffer(400, seed=5)
    batch = buf.sample(4000, np.random.default_rng(0), relabel=1.0)
    a = buf.hindsight()[:, 0][batch.reward.numpy().astype(int)]  # rows are stored in step order here
    goal = batch.goal.numpy()
    np.testing.assert_array_equal(goal[a >= 0, 0], a[a >= 0])
    assert (goal[:, 0] != goal[:, 1]).all()
    assert len(np.unique(goal[a < 0], axis=0)) == 6  # no later grab: any pair
    with pytest.raises(ValueError, match="held"):
        ReplayBuffer(3, 4, 2, 2).hindsight()


def test_sampling_an_empty_buffer_is_an_error():
    buf = ReplayBuffer(2, 3, 1, 1, BufferConfig(capacity=4))
    with pytest.raises(ValueError, match="empty"):
        buf.sample(2, np.random.default_rng(0))


def test_a_million_magnetic_blocks_transitions_fit_well_under_a_gibibyte():
    env = gym.make("coil/MagneticBlocks-v0", num_objects=4)
    buf = ReplayBuffer.for_spaces(
        env.observation_space, env.action_space, BufferConfig(capacity=1_000_000), extras={"labels": ((7,), np.bool_)}
    )
    assert buf.objects.dtype == np.float32
    assert buf.nbytes < 0.5 * 2**30


def test_plain_box_observations_are_stored_as_one_object():
    env = gym.make("Pendulum-v1")
    buf = ReplayBuffer.for_spaces(env.observation_space, env.action_space, BufferConfig(capacity=10))
    obs, _ = env.reset(seed=0)
    nxt, r, te, tr, _ = env.step(env.action_space.sample())
    buf.add(obs, np.array([0.5], np.float32), r, nxt, te)
    batch = buf.sample(3, np.random.default_rng(0))
    assert batch.objects.shape == (3, 1, 3) and batch.agent.shape == (3, 0)
    torch.testing.assert_close(batch.objects[0, 0], torch.as_tensor(obs, dtype=torch.float32))


@pytest.mark.parametrize(
    "kwargs, match",
    [({"capacity": 0}, "capacity"), ({"intervention": "swap"}, "intervention"), ({"noise_std": -1.0}, "noise_std")],
)
def test_buffer_config_is_validated(kwargs, match):
    with pytest.raises(ValueError, match=match):
        BufferConfig(**kwargs)


def test_largest_changes_are_the_top_quantile_of_squared_change_without_velocities():
    # 200 transitions of 3 objects with columns x, vx, z: object 1 jumps in z at rows 10 and 50,
    # object 2 moves 0.5 in x at row 70; velocities change hugely everywhere and must not count
    rng = np.random.default_rng(0)
    objects = rng.normal(size=(200, 3, 3)).astype(np.float32)
    next_objects = objects.copy()
    next_objects[:, :, 1] += 100.0 * rng.normal(size=(200, 3))  # vx
    next_objects[:, :, 0] += 1e-3 * rng.normal(size=(200, 3))  # tiny drift in x
    next_objects[[10, 50], 1, 2] += 1.0
    next_objects[70, 2, 0] += 0.5
    buf = ReplayBuffer(3, 3, 0, 1, BufferConfig(capacity=200), object_columns=("x", "vx", "z"))
    for o, o2 in zip(objects, next_objects):
        buf.add({"objects": o, "agent": np.zeros(0), "goal": np.array([0, 1])}, [0.0], 0.0, {"objects": o2, "agent": np.zeros(0), "goal": np.array([0, 1])}, False)
    np.testing.assert_array_equal(buf.change_columns, [0, 2])
    top = largest_changes(objects, next_objects, buf.change_columns, 1 - 3 / 600)  # the 3 largest of 600 pairs
    assert sorted(map(tuple, top.tolist())) == [(10, 1), (50, 1), (70, 2)]
    np.testing.assert_array_equal(buf.change_pool(), largest_changes(objects, next_objects, buf.change_columns, CHANGE_QUANTILE))
    # the pool is what a hand loop over every pair finds
    score = {(t, k): (next_objects[t, k, 0] - objects[t, k, 0]) ** 2 + (next_objects[t, k, 2] - objects[t, k, 2]) ** 2 for t in range(200) for k in range(3)}
    cut = np.quantile(list(score.values()), 0.9)
    expected = sorted(p for p, v in score.items() if v >= cut)
    assert sorted(map(tuple, largest_changes(objects, next_objects, buf.change_columns, 0.9).tolist())) == expected


def test_change_rich_batches_put_the_changed_object_as_a_and_another_as_b():
    rng = np.random.default_rng(1)
    buf = ReplayBuffer(3, 2, 1, 1, BufferConfig(capacity=650), object_columns=("x", "y"))
    moved = {}
    for t in range(650):  # 1,950 (row, object) pairs: the top 0.5% are the 10 moves
        o = rng.normal(size=(3, 2)).astype(np.float32)
        o2 = o.copy()
        if t % 65 == 7:  # one object in ten rows makes a large move
            moved[t] = t % 3
            o2[t % 3, 0] += 5.0
        goal = np.array([t % 3, (t + 1) % 3]) if t % 2 else np.array([(t + 2) % 3, t % 3])  # half of them have the mover as B
        buf.add({"objects": o, "agent": np.zeros(1), "goal": goal}, [0.0], 0.0, {"objects": o2, "agent": np.zeros(1), "goal": goal}, False)
    batch = buf.sample(400, np.random.default_rng(2), changes=0.25)
    first = 100
    rows = (batch.next_objects[:first] - batch.objects[:first])[..., 0].abs().argmax(1)  # the object that moved
    a, b = batch.goal[:first, 0], batch.goal[:first, 1]
    assert (batch.next_objects[:first] - batch.objects[:first]).abs().max(-1).values.max(-1).values.min() >= 4.99
    assert torch.equal(a, rows) and bool((b != a).all())
    assert len({tuple(r.tolist()) for r in batch.objects[:first, :, 0]}) == 10  # every pool row gets drawn
    rest = batch.objects[first:]  # uniform: mostly rows without a move
    assert float(((batch.next_objects[first:] - rest).abs() > 1).any(-1).any(-1).float().mean()) < 0.1


def test_change_rich_batches_need_two_objects():
    buf = ReplayBuffer(1, 2, 0, 1, BufferConfig(capacity=10))
    buf.add({"objects": np.zeros((1, 2)), "agent": np.zeros(0), "goal": np.zeros(2)}, [0.0], 0.0, {"objects": np.ones((1, 2)), "agent": np.zeros(0), "goal": np.zeros(2)}, False)
    with pytest.raises(ValueError, match="two or more objects"):
        buf.sample(4, np.random.default_rng(0), changes=0.5)
