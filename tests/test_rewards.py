"""Intrinsic rewards: the pure functions against hand computations and a closed-form successor
feature, the modules' models learning, and COIL-Forward singling out interactions."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
import torch

import coil  # noqa: F401
from coil.analysis import pilot_play
from coil.config import BufferConfig, NetConfig, RewardConfig, SACConfig
from coil.envs.pilots import stacking_pilot
from coil.rewards import (
    METHODS,
    RunningScale,
    coil_forward_reward,
    coil_sf_reward,
    gather_object,
    intervene,
    make_reward,
    oracle_reward,
    oracle_table,
    prediction_error,
    sf_td_target,
)
from coil.sac import SAC

NET = NetConfig(hidden=32, heads=2)


def test_intervene_replaces_only_object_b_in_every_copy():
    objects = torch.arange(2 * 3 * 2, dtype=torch.float32).view(2, 3, 2)
    index = torch.tensor([2, 0])
    cf = -torch.arange(2 * 4 * 2, dtype=torch.float32).view(2, 4, 2) - 1
    out = intervene(objects, index, cf)
    assert out.shape == (2, 4, 3, 2)
    for b in range(2):
        for k in range(4):
            for i in range(3):
                expected = cf[b, k] if i == index[b] else objects[b, i]
                torch.testing.assert_close(out[b, k, i], expected)
    torch.testing.assert_close(gather_object(objects, index), torch.stack([objects[0, 2], objects[1, 0]]))


def test_reward_functions_on_hand_computed_values():
    o_a_next = torch.tensor([[1.0, 2.0], [0.0, 0.0]])
    pred_cf = torch.tensor([[[1.0, 2.0], [2.0, 2.0]], [[3.0, 4.0], [0.0, 0.0]]])  # K = 2
    torch.testing.assert_close(coil_forward_reward(o_a_next, pred_cf), torch.tensor([0.5, 12.5]))
    torch.testing.assert_close(coil_sf_reward(o_a_next, pred_cf), torch.tensor([0.5, 12.5]))
    torch.testing.assert_close(prediction_error(o_a_next, torch.tensor([[0.0, 0.0], [1.0, 1.0]])), torch.tensor([5.0, 2.0]))


def test_successor_feature_td_target_has_the_closed_form_fixed_point():
    """On a Markov chain, iterating the TD target converges to (I - gamma P)^-1 Phi (eq. 4)."""
    rng = np.random.default_rng(0)
    p = rng.random((5, 5))
    p /= p.sum(1, keepdims=True)
    phi = rng.normal(size=(5, 3))
    gamma = 0.8
    closed_form = np.linalg.solve(np.eye(5) - gamma * p, phi)
    psi = torch.zeros(5, 3, dtype=torch.float64)
    phi_t, p_t = torch.as_tensor(phi), torch.as_tensor(p)
    for _ in range(200):
        psi = sf_td_target(phi_t, p_t @ psi, torch.zeros(5, dtype=torch.float64), gamma)  # expected next Psi
    np.testing.assert_allclose(psi.numpy(), closed_form, atol=1e-8)
    # a terminal transition bootstraps nothing
    torch.testing.assert_close(sf_td_target(phi_t, psi, torch.ones(5, dtype=torch.float64), gamma), phi_t)


def test_running_scale_brings_rewards_to_unit_rms():
    scale = RunningScale(momentum=0.05)
    g = torch.Generator().manual_seed(0)
    for _ in range(300):
        out = scale(7.0 * torch.rand(256, generator=g) ** 3)
    assert (out**2).mean().sqrt().item() == pytest.approx(1.0, rel=0.15)


def pilot_data(steps: int, num_objects: int = 3, seed: int = 0):
    """Stacking Box transitions, most from the noisy pilot (so interactions happen), some random."""
    env = gym.make("coil/StackingBox-v1", num_objects=num_objects)
    return env, pilot_play(env, steps, seed, pilot_fraction=0.7, oracle_samples=0)  # (coil.analysis)


@pytest.fixture(scope="module")
def data():
    return pilot_data(3000)


@pytest.mark.parametrize("method", [m for m in METHODS if m != "oracle"])  # the oracle: below
def test_every_method_gives_finite_per_transition_rewards_and_its_model_learns(method, data):
    env, buf = data
    agent = SAC(env.observation_space, env.action_space, SACConfig(), NET, seed=0)
    reward = make_reward(method, agent.dims, agent.action_dim, buf, agent.policy, NET, RewardConfig(lr=1e-3), seed=0)
    rng = np.random.default_rng(0)
    fixed = buf.sample(256, rng)
    first = reward.update(fixed).get("model_loss")
    for _ in range(60):
        reward.update(buf.sample(256, rng))
    r = reward(fixed)
    assert r.shape == (256,) and torch.isfinite(r).all()
    if method in ("sparse-gt", "extrinsic"):
        torch.testing.assert_close(r, fixed.reward)
    elif method != "sid":  # SID's TD loss moves with its own target
        assert reward.update(fixed)["model_loss"] < first


def test_coil_forward_reward_is_highest_on_the_stacking_transitions(data):
    """After fitting the forward model, the counterfactual reward singles out the steps at which A
    is put on B or rests on it: there, moving B elsewhere changes where A ends up (a resting A
    drops with B gone, ``BufferConfig.settle``, the default)."""
    env, buf = data
    agent = SAC(env.observation_space, env.action_space, SACConfig(), NET, seed=0)
    reward = make_reward("coil-forward", agent.dims, agent.action_dim, buf, agent.policy, NET, RewardConfig(lr=2e-3, normalize=False), seed=0)
    rng = np.random.default_rng(1)
    for _ in range(800):
        reward.update(buf.sample(256, rng))
    stacked = buf.extras["onset"][: len(buf)]
    assert stacked.sum() >= 10
    batch = buf.all_transitions()
    r = reward(batch)
    on_b = batch.extras["onset"] | batch.extras["labels"][:, env.unwrapped.LABELS.index("Stack-AB")]
    assert r[on_b].mean() > 5 * r[~on_b].mean()


def test_with_a_counterfactual_equal_to_the_facts_coil_forward_is_the_models_own_error(data):
    """With a counterfactual identical to the facts (gaussian intervention of zero noise), B cannot
    matter: the paper's reward against the observed next state is then the model's prediction
    error, Forward-Curiosity's reward."""
    env, buf = data
    agent = SAC(env.observation_space, env.action_space, SACConfig(), NET, seed=0)
    same = dataclasses.replace(buf.config, intervention="gaussian", noise_std=0.0)
    buf.config, saved = same, buf.config
    try:
        batch = buf.sample(256, np.random.default_rng(3))
        torch.manual_seed(5)
        coil_forward = make_reward("coil-forward", agent.dims, agent.action_dim, buf, agent.policy, NET, RewardConfig(normalize=False), seed=0)(batch)
        torch.manual_seed(5)
        curiosity = make_reward("forward-curiosity", agent.dims, agent.action_dim, buf, agent.policy, NET, RewardConfig(normalize=False), seed=0)
    finally:
        buf.config = saved
    torch.testing.assert_close(coil_forward, curiosity(batch))  # the same untrained model
    assert coil_forward.mean() > 1e-3


def test_unknown_method_is_rejected(data):
    env, buf = data
    agent = SAC(env.observation_space, env.action_space, SACConfig(), NET, seed=0)
    with pytest.raises(ValueError, match="method"):
        make_reward("empowerment", agent.dims, agent.action_dim, buf, agent.policy, NET, RewardConfig())


def stacked_pair_env(env_id="coil/StackingBox-v1"):
    """Stacking Box with box 0 (A) resting on box 1 (B) and box 2 far away."""
    env = gym.make(env_id, num_objects=3).unwrapped
    obs, _ = env.reset(seed=0, options={"goal": (0, 1), "layout": {"objects": np.array([[0.0, 0.0], [1.2, 0.0], [-2.0, -2.0]]), "agent": np.array([0.0, 0.0])}})
    for _ in range(10):  # carry 0 onto 1 with the pilot
        obs, *_ = env.step(stacking_pilot(obs))
    assert env._support[0] == 1
    return env, obs


def test_oracle_is_positive_when_a_rests_on_b_and_exactly_zero_when_they_are_apart():
    env, obs = stacked_pair_env()
    scratch = gym.make("coil/StackingBox-v1", num_objects=3)
    idle = np.array([0.0, 0.0, -1.0], dtype=np.float32)
    elsewhere = np.array([[2.0, 2.0, 0, 0, 0, 0], [-2.0, 2.0, 0, 0, 0, 0]], dtype=np.float32)
    state = env.get_state()
    next_obs = env.step(idle)[0]
    assert oracle_reward(scratch, state, idle, next_obs, 0, 1, elsewhere) >= 1.0  # A falls a level: (1 - 0)^2 in z alone
    # the goal (0, 2): box 2 is nowhere near A, so moving it changes nothing for A, exactly
    state = env.get_state()
    next_obs = env.step(idle)[0]
    assert oracle_reward(scratch, state, idle, next_obs, 0, 2, elsewhere) == 0.0


def test_the_oracle_table_pays_only_the_pair_that_interacts_and_only_that_way_round():
    """A (box 0) rests on B (box 1), box 2 stands alone, every counterfactual state of B is far
    from all three: only the goal (0, 1) changes A's next state (A falls a level); moving the top
    box does not move the one under it, and box 2 takes part in nothing."""
    from coil.buffer import ReplayBuffer, object_columns

    env, obs = stacked_pair_env()
    scratch = gym.make("coil/StackingBox-v1", num_objects=3)
    far = {**obs, "objects": np.array([[2.0, 2.0, 0, 0, 0, 0], [-2.0, 2.0, 0, 0, 0, 0], [2.0, -2.0, 0, 0, 0, 0]], dtype=np.float32)}
    buffer = ReplayBuffer.for_spaces(env.observation_space, env.action_space, BufferConfig(capacity=4), object_columns=object_columns(env))
    buffer.add(far, np.zeros(3, dtype=np.float32), 0.0, far, False)  # the only states the intervention can draw
    idle = np.array([0.0, 0.0, -1.0], dtype=np.float32)
    state = env.get_state()
    next_obs = env.step(idle)[0]
    table = oracle_table(scratch, buffer, state, idle, obs, next_obs, 4, np.random.default_rng(0))
    assert table.shape == (3, 3) and table[0, 1] >= 1.0
    expected_zero = np.ones((3, 3), dtype=bool)
    expected_zero[0, 1] = False
    assert (table[expected_zero] == 0.0).all()


def test_the_oracle_pays_a_relabelled_goal_from_its_stored_table():
    from coil.buffer import ReplayBuffer, object_columns

    env = gym.make("coil/StackingBox-v1", num_objects=3)
    buffer = ReplayBuffer.for_spaces(
        env.observation_space, env.action_space, BufferConfig(capacity=4), extras={"oracle": ((3, 3), np.float32)}, object_columns=object_columns(env)
    )
    obs, _ = env.reset(seed=0)
    table = np.arange(9, dtype=np.float32).reshape(3, 3)  # goal (a, b) pays 3a + b
    buffer.add(obs, env.action_space.sample(), 0.0, obs, False, {"oracle": table})
    batch = buffer.sample(64, np.random.default_rng(0), relabel=1.0)
    assert len({tuple(g) for g in batch.goal.tolist()}) > 1  # the goals were relabelled
    reward = make_reward("oracle", (3, 6, 3), 3, buffer, None, NetConfig(), RewardConfig(normalize=False))
    np.testing.assert_array_equal(reward.raw(batch).numpy(), 3 * batch.goal[:, 0].numpy() + batch.goal[:, 1].numpy())


def test_a_held_b_is_never_moved_though_the_freed_cursor_would_grab_a():
    """Box 1 (B) stacked on box 0 (A) and held again: "had B been elsewhere" the cursor, grab still
    on, would pick up A. That is the agent's doing, not an interaction of A and B, so the oracle
    (like the learned rewards' interventions) leaves a held B where it is: reward 0."""
    env = gym.make("coil/StackingBox-v1", num_objects=3).unwrapped
    layout = {"objects": np.array([[0.0, 0.0], [1.2, 0.0], [-2.0, -2.0]]), "agent": np.array([1.2, 0.0])}
    obs, _ = env.reset(seed=0, options={"goal": (1, 0), "layout": layout})
    for _ in range(10):  # carry 1 onto 0 with the pilot
        obs, *_ = env.step(stacking_pilot(obs))
    for _ in range(5):  # the cursor over the stack's centre, grab off; then grab box 1 again
        to_centre = np.clip((obs["objects"][1, :2] - obs["agent"][:2]) * 5, -1, 1)
        obs, *_ = env.step(np.array([*to_centre, -1.0], dtype=np.float32))
    hold = np.array([0.0, 0.0, 1.0], dtype=np.float32)
    obs, *_ = env.step(hold)
    assert env._support[1] == 0 and env._held == 1
    state = env.get_state()
    next_obs = env.step(hold)[0]
    elsewhere = np.array([[2.0, 2.0, 0, 0, 0, 0]], dtype=np.float32)
    scratch = gym.make("coil/StackingBox-v1", num_objects=3)
    moved = scratch.unwrapped
    moved.set_state(moved.intervene(state, 1, elsewhere[0]))
    moved.step(hold)
    assert moved._held == 0  # freed, the cursor grabs A
    assert oracle_reward(scratch, state, hold, next_obs, 0, 1, elsewhere) == 0.0
    assert oracle_reward(scratch, state, hold, next_obs, 0, 1, elsewhere, move_held=True) > 0.1  # the paper's plain sampling


def test_a_b_grabbed_off_a_at_this_step_is_not_moved_either():
    """Box 1 (B) on box 0 (A), nothing held, and the cursor grabs: it takes B, the topmost. Had B
    been elsewhere it would have taken A. A policy found this (grab B, drop it back, again): the
    grab onset keeps B where it is, in the oracle and in the learned rewards' interventions."""
    from coil.buffer import ReplayBuffer, object_columns
    from coil.config import BufferConfig

    env = gym.make("coil/StackingBox-v1", num_objects=3).unwrapped
    layout = {"objects": np.array([[0.0, 0.0], [1.2, 0.0], [-2.0, -2.0]]), "agent": np.array([1.2, 0.0])}
    obs, _ = env.reset(seed=0, options={"goal": (0, 1), "layout": layout})
    for _ in range(10):  # carry 1 onto 0 with the pilot (its goal: 1 on 0)
        obs, *_ = env.step(stacking_pilot({**obs, "goal": np.array([1, 0])}))
    for _ in range(5):  # the cursor over the stack's centre, grab off
        to_centre = np.clip((obs["objects"][1, :2] - obs["agent"][:2]) * 5, -1, 1)
        obs, *_ = env.step(np.array([*to_centre, -1.0], dtype=np.float32))
    assert env._support[1] == 0 and env._held == -1
    state, grab = env.get_state(), np.array([0.0, 0.0, 1.0], dtype=np.float32)
    next_obs = env.step(grab)[0]
    assert env._held == 1
    elsewhere = np.array([[2.0, 2.0, 0, 0, 0, 0]], dtype=np.float32)
    scratch = gym.make("coil/StackingBox-v1", num_objects=3)
    assert oracle_reward(scratch, state, grab, next_obs, 0, 1, elsewhere, move_held=True) > 0.1  # the cursor takes A
    assert oracle_reward(scratch, state, grab, next_obs, 0, 1, elsewhere) == 0.0
    buf = ReplayBuffer.for_spaces(env.observation_space, env.action_space, BufferConfig(capacity=10), object_columns=object_columns(env))
    buf.add(obs, grab, 0.0, next_obs, False)
    o_b, o_b_next = torch.as_tensor(obs["objects"][1:2]), torch.as_tensor(next_obs["objects"][1:2])
    cf = buf.counterfactual(o_b, 8, np.random.default_rng(0), o_b_next=o_b_next)
    torch.testing.assert_close(cf, o_b.expand(8, -1).unsqueeze(0))  # kept
    assert not torch.equal(buf.counterfactual(o_b, 8, np.random.default_rng(0)), cf)  # without the next state: moved


def test_oracle_on_magnetic_blocks_sees_the_weight_of_a_connected_block():
    from coil.envs import magnetic_blocks as mb

    h = mb.BLOCK_HALF
    env = gym.make("coil/MagneticBlocks-v0", num_objects=3).unwrapped
    layout = np.array([[0.0, 0.0, 0.0], [2 * h + 0.02, 0.0, 0.0], [-2.0, 2.0, 0.3]])
    env.reset(seed=0, options={"goal": (0, 1), "layout": {"objects": layout, "agent": np.array([-h - mb.AGENT_RADIUS - 0.02, 0.0])}})
    env.step(np.array([0.0, 0.0, 0.0, -1.0]))
    assert env._connected[0, 1]
    scratch = gym.make("coil/MagneticBlocks-v0", num_objects=3)
    push = np.array([1.0, 0.0, 0.0, -1.0], dtype=np.float32)
    for _ in range(3):
        env.step(push)  # the agent pushes A, dragging B along
    elsewhere = np.array([[2.0, -2.0, 1, 0, 0, 0, 0, 0, 0]], dtype=np.float32)
    state = env.get_state()
    next_obs = env.step(push)[0]
    assert oracle_reward(scratch, state, push, next_obs, 0, 1, elsewhere) > 1e-4  # A alone moves faster
    state = env.get_state()
    next_obs = env.step(push)[0]
    assert oracle_reward(scratch, state, push, next_obs, 0, 2, elsewhere) == 0.0  # block 2 is not involved


def test_intervene_leaves_the_original_snapshot_untouched():
    env, _ = stacked_pair_env()
    state = env.get_state()
    moved = env.intervene(state, 1, np.array([2.0, 2.0, 0, 0, 0, 0]))
    assert state["support"][0] == 1 and moved["support"][0] == -1
    np.testing.assert_allclose(moved["xy"][1], [2.0, 2.0])
    assert not np.allclose(state["xy"][1], [2.0, 2.0])


def test_settled_counterfactual_levels_match_the_simulators_intervention():
    """Box 2 on box 1 on box 0, box 3 apart: moving box k elsewhere, the levels `settle` gives
    every box are the ones the simulator's own intervention shows."""
    from coil.buffer import ReplayBuffer
    from coil.config import BufferConfig
    from coil.rewards import counterfactual_objects

    env = gym.make("coil/StackingBox-v1", num_objects=4).unwrapped
    layout = {"objects": np.array([[0.0, 0.0], [1.2, 0.0], [1.2, 1.2], [-2.0, -2.0]]), "agent": np.array([1.2, 0.0])}
    obs, _ = env.reset(seed=0, options={"goal": (1, 0), "layout": layout})
    for goal in ((1, 0), (2, 1)):  # 1 onto 0, then 2 onto the stack
        env._set_goal(goal)
        obs = env._observation()
        for _ in range(12):
            obs, *_ = env.step(stacking_pilot(obs))
        obs, *_ = env.step(np.array([0.0, 0.0, -1.0], dtype=np.float32))  # let go
    assert list(env._support) == [-1, 0, 1, -1]
    state = env.get_state()
    buf = ReplayBuffer(4, 6, 3, 3, BufferConfig(capacity=4, settle=True), object_columns=env.object_columns)
    elsewhere = np.array([2.0, 2.0, 0, 0, 0, 0], dtype=np.float32)
    buf.add({**obs, "objects": np.tile(elsewhere, (4, 1))}, np.zeros(3, np.float32), 0.0, obs, False)  # the only row to draw
    objects = torch.as_tensor(obs["objects"]).unsqueeze(0)
    for k in range(4):
        settled = counterfactual_objects(buf, objects, torch.tensor([[(k + 1) % 4, k]]), 1, np.random.default_rng(0))[0, 0]
        env.set_state(env.intervene(state, k, elsewhere))
        np.testing.assert_allclose(settled[:, 2].numpy(), env._observation()["objects"][:, 2], err_msg=f"moving box {k}")


def test_the_oracles_counterfactual_rows_follow_the_buffers_intervention():
    from coil.buffer import ReplayBuffer, object_columns
    from coil.config import BufferConfig
    from coil.rewards import counterfactual_rows

    env = gym.make("coil/StackingBox-v1", num_objects=3)
    obs, _ = env.reset(seed=0, options={"goal": (0, 1)})
    buf = ReplayBuffer.for_spaces(env.observation_space, env.action_space, BufferConfig(capacity=10, intervention="gaussian", noise_std=0.1), object_columns=object_columns(env))
    buf.add(obs, np.zeros(3, np.float32), 0.0, obs, False)
    rows = counterfactual_rows(buf, obs, 200, np.random.default_rng(0))
    assert rows.shape == (200, 6)
    np.testing.assert_allclose(rows[:, :2].mean(0), obs["objects"][1, :2], atol=0.03)  # around B itself
    assert 0.07 < rows[:, 0].std() < 0.13
