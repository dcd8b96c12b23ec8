"""Goal-conditioned SAC: reproducibility, the losses against closed forms, checkpoints, configs."""

from __future__ import annotations

import io

import gymnasium as gym
import numpy as np
import pytest
import torch

import coil  # noqa: F401
from coil.buffer import ReplayBuffer
from coil.config import BufferConfig, NetConfig, SACConfig
from coil.sac import SAC, compute_loss_pi, compute_loss_q, holding_column, polyak_update, twin_mean

SMALL = NetConfig(hidden=32, heads=2, mlp_layers=2)


def collect(env_id: str, steps: int, seed: int = 0, **kwargs) -> tuple[gym.Env, ReplayBuffer]:
    env = gym.make(env_id, **kwargs)
    buf = ReplayBuffer.for_spaces(env.observation_space, env.action_space, BufferConfig(capacity=10_000))
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    for _ in range(steps):
        a = env.action_space.sample()
        nxt, r, te, tr, _ = env.step(a)
        buf.add(obs, a, r, nxt, te)
        obs = env.reset()[0] if te or tr else nxt
    return env, buf


def params(agent: SAC) -> torch.Tensor:
    return torch.cat([p.detach().flatten() for p in agent.actor_params + agent.critic_params])


@pytest.mark.parametrize("env_id", ["coil/StackingBox-v1", "Pendulum-v1"])
def test_seeded_training_is_reproducible_on_the_cpu(env_id):
    env, buf = collect(env_id, 300)
    runs = []
    for seed in (0, 0, 1):
        agent = SAC(env.observation_space, env.action_space, SACConfig(batch_size=32), SMALL, seed=seed)
        rng = np.random.default_rng(seed)
        for _ in range(20):
            agent.update(buf.sample(32, rng))
        runs.append(params(agent))
    torch.testing.assert_close(runs[0], runs[1], rtol=0, atol=0)
    assert not torch.equal(runs[0], runs[2])


def test_critic_learns_a_known_reward_with_no_bootstrapping():
    """With gamma = 0 the soft Q target is just the reward: here a known function of the action."""
    env, buf = collect("coil/StackingBox-v1", 2000, num_objects=3)
    agent = SAC(env.observation_space, env.action_space, SACConfig(gamma=0.0, batch_size=128, lr_critic=1e-3), SMALL, seed=0)
    rng = np.random.default_rng(0)

    def reward_fn(batch):
        return batch.action[:, 0] - 0.5 * batch.action[:, 1] ** 2  # in env units

    for _ in range(1000):
        agent.update(buf.sample(128, rng), reward_fn)
    batch = buf.sample(512, rng)
    unit = batch._replace(action=agent.to_unit_action(batch.action))
    with torch.no_grad():
        q1, q2 = agent.critic(unit.obs, unit.action)
    target = reward_fn(batch)
    assert torch.mean((q1 - target) ** 2) < 0.02 * target.var()
    assert torch.mean((q2 - target) ** 2) < 0.02 * target.var()


def test_entropy_temperature_falls_while_the_policy_is_too_random():
    env, buf = collect("Pendulum-v1", 500)
    agent = SAC(env.observation_space, env.action_space, SACConfig(init_alpha=1.0, lr_alpha=1e-2, target_entropy=-5.0), SMALL, seed=0)
    rng = np.random.default_rng(0)
    for _ in range(50):
        info = agent.update(buf.sample(64, rng))
    assert info["entropy"] > -5.0 and agent.alpha < 0.8


def test_polyak_update_is_the_textbook_average():
    params_ = [torch.randn(3, 4), torch.randn(5)]
    targets = [torch.randn(3, 4), torch.randn(5)]
    expected = [0.9 * t + 0.1 * p for p, t in zip(params_, targets)]
    polyak_update(params_, targets, 0.1)
    for t, e in zip(targets, expected):
        torch.testing.assert_close(t, e)


def test_actions_respect_the_env_bounds():
    env = gym.make("Pendulum-v1")
    agent = SAC(env.observation_space, env.action_space, SACConfig(), SMALL, seed=0)
    obs, _ = env.reset(seed=0)
    actions = np.array([agent.act(obs) for _ in range(200)])
    assert actions.shape == (200, 1) and np.all(np.abs(actions) <= 2.0) and actions.std() > 0.3
    assert np.abs(actions).max() > 1.0  # rescaled from [-1, 1] to [-2, 2]
    np.testing.assert_array_equal(agent.act(obs, deterministic=True), agent.act(obs, deterministic=True))


def test_one_pass_for_many_observations_acts_as_one_pass_for_each():
    env = gym.make("coil/StackingBox-v1", num_objects=3)
    agent = SAC(env.observation_space, env.action_space, SACConfig(), SMALL, seed=0)
    observations = [env.reset(seed=k)[0] for k in range(5)]
    together = agent.act_batch(observations, deterministic=True)
    assert together.shape == (5, 3)
    np.testing.assert_allclose(together, [agent.act(o, deterministic=True) for o in observations], atol=1e-6)


def test_state_dict_round_trip_continues_identically():
    env, buf = collect("coil/StackingBox-v1", 300)
    a = SAC(env.observation_space, env.action_space, SACConfig(batch_size=32), SMALL, seed=0)
    rng = np.random.default_rng(0)
    for _ in range(5):
        a.update(buf.sample(32, rng))
    b = SAC(env.observation_space, env.action_space, SACConfig(batch_size=32), SMALL, seed=7)
    saved = io.BytesIO()
    torch.save(a.state_dict(), saved)  # through a file, as a checkpoint goes
    saved.seek(0)
    b.load_state_dict(torch.load(saved, weights_only=True))
    batch = buf.sample(32, rng)
    a.update(batch)
    b.update(batch)
    torch.testing.assert_close(params(a), params(b), rtol=0, atol=0)
    obs, _ = env.reset(seed=1)
    np.testing.assert_array_equal(a.act(obs), b.act(obs))


def test_the_policy_loss_trains_the_actor_only_and_the_critic_loss_the_critics_only():
    env, buf = collect("coil/StackingBox-v1", 300)
    agent = SAC(env.observation_space, env.action_space, SACConfig(batch_size=32), NetConfig(hidden=16, heads=2), seed=0)
    batch = buf.sample(32, np.random.default_rng(0))
    loss_q, _ = compute_loss_q(agent, batch._replace(action=agent.to_unit_action(batch.action)), batch.reward)
    loss_pi, _ = compute_loss_pi(agent, batch.obs)
    loss_pi.backward(inputs=agent.actor_params)
    assert all(p.grad is not None for p in agent.actor_params)  # its head and its own encoder
    assert {id(p) for p in agent.actor.encoder.parameters()} <= {id(p) for p in agent.actor_params}
    assert all(p.grad is None for p in agent.critic_params)
    loss_q.backward()
    assert all(p.grad is not None for p in agent.critic.encoder.parameters())
    assert not {id(p) for p in agent.actor_params} & {id(p) for p in agent.critic_params}  # no weight shared


def test_the_critics_attention_reads_the_action():
    """The action enters the critics' encoder (the agent's token), not only their heads: changing it
    changes the encoding the heads read (``coil.nets.TwinCritic``)."""
    env, buf = collect("coil/StackingBox-v1", 300)
    agent = SAC(env.observation_space, env.action_space, SACConfig(batch_size=8), NetConfig(hidden=16, heads=2), seed=0)
    obs = buf.sample(8, np.random.default_rng(0)).obs
    one, other = torch.zeros(8, 3), torch.ones(8, 3)
    with torch.no_grad():
        assert not torch.allclose(agent.critic.encoder(obs, one), agent.critic.encoder(obs, other))


def test_the_heads_split_on_the_agents_holding_flag():
    """With the env's ``holding_column`` the actor's head and each Q head have a twin for the rows
    where the agent holds an object: those rows read only the twins, the others only the first
    heads, on the same encoders (``nets.by_holding``); without it, or with
    ``NetConfig(holding_heads=False)``, there is one head each."""
    env, buf = collect("coil/StackingBox-v1", 300)
    column = holding_column(env)
    # the columns that test_stacking_box / test_magnetic_blocks see turn 1 on a grab; none without a grab
    assert column == 2 and holding_column(gym.make("coil/MagneticBlocks-v0")) == 7 and holding_column(gym.make("Pendulum-v1")) is None
    agent = SAC.for_env(env, SACConfig(batch_size=16), SMALL, seed=0)  # the trainer's way: the env's column
    obs = buf.sample(16, np.random.default_rng(0)).obs
    agent_in = obs.agent.clone()
    agent_in[:8, column], agent_in[8:, column] = 0.0, 1.0  # rows 0-7 hold nothing, 8-15 hold a box
    obs = obs._replace(agent=agent_in)
    action = torch.zeros(16, 3)
    with torch.no_grad():
        x_actor, x_critic = agent.actor.encoder(obs), torch.cat([agent.critic.encoder(obs, action), action], dim=-1)
        mu, _ = agent.actor.distribution(obs)
        q1, q2 = agent.critic(obs, action)
        torch.testing.assert_close(mu[:8], agent.actor.head(x_actor[:8]).chunk(2, -1)[0])
        torch.testing.assert_close(mu[8:], agent.actor.head_holding(x_actor[8:]).chunk(2, -1)[0])
        torch.testing.assert_close(q1[:8], agent.critic.q1(x_critic[:8]).squeeze(-1))
        torch.testing.assert_close(q2[8:], agent.critic.q2_holding(x_critic[8:]).squeeze(-1))
    agent.critic(obs, action)[0][:8].sum().backward()  # rows that hold nothing: no gradient for the holding twins
    assert agent.critic.q1_holding[0].weight.grad is None or not agent.critic.q1_holding[0].weight.grad.any()
    assert agent.critic.q1[0].weight.grad.abs().sum() > 0
    for plain in (SAC(env.observation_space, env.action_space, SACConfig(), SMALL, seed=0),
                  SAC(env.observation_space, env.action_space, SACConfig(), NetConfig(hidden=32, heads=2, holding_heads=False), seed=0, holding_column=column)):
        assert plain.actor.head_holding is None and plain.critic.q1_holding is None


def test_the_twin_critics_combine_by_their_mean_in_the_target_and_the_actor_loss():
    """Raising one head's output by d moves the critics' target by gamma (1 - done) d / 2 and the
    actor's loss by -d / 2: the mean of the heads, where clipped double Q's minimum would move
    them by 0 or d (``sac.twin_mean``; docs/results.md on why)."""
    env, buf = collect("coil/StackingBox-v1", 300)
    agent = SAC(env.observation_space, env.action_space, SACConfig(batch_size=64), SMALL, seed=0)
    batch = buf.sample(64, np.random.default_rng(0))
    batch = batch._replace(action=agent.to_unit_action(batch.action))
    start, d = agent.generator.get_state(), 0.8

    def losses():
        agent.generator.set_state(start)
        _, info = compute_loss_q(agent, batch, batch.reward)
        return info["q_target"].item(), compute_loss_pi(agent, batch.obs)[0].item()

    target, loss_pi = losses()
    with torch.no_grad():
        agent.critic_target.q2[-1].bias += d
        agent.critic.q2[-1].bias += d
    shifted_target, shifted_loss_pi = losses()
    expected = agent.config.gamma * d / 2 * (1 - batch.done).mean().item()
    assert shifted_target - target == pytest.approx(expected, abs=1e-5)
    assert shifted_loss_pi - loss_pi == pytest.approx(-d / 2, abs=1e-5)


def test_sac_runs_on_magnetic_blocks_observations():
    env, buf = collect("coil/MagneticBlocks-v0", 200)
    agent = SAC(env.observation_space, env.action_space, SACConfig(batch_size=16), SMALL, seed=0)
    info = agent.update(buf.sample(16, np.random.default_rng(0)))
    assert all(torch.isfinite(torch.as_tensor(v)).all() for v in info.values())
    assert agent.act(env.reset(seed=0)[0]).shape == (4,)


def test_cuda_requested_without_a_gpu_is_a_clear_error():
    if torch.cuda.is_available():
        pytest.skip("this machine has a GPU")
    env = gym.make("Pendulum-v1")
    with pytest.raises(ValueError, match="cuda"):
        SAC(env.observation_space, env.action_space, SACConfig(device="cuda"))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"gamma": 1.5}, "gamma"),
        ({"batch_size": 0}, "batch_size"),
        ({"tau": -0.1}, "tau"),
        ({"device": "tpu"}, "device"),
        ({"warmup_steps": 1.5}, "warmup_steps"),
        ({"lr_actor": "fast"}, "lr_actor"),
    ],
)
def test_sac_config_is_validated(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SACConfig(**kwargs)


def fitted_one_state_critic() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Critics trained on a single state that leads back to itself, reward -(a - 0.5)^2, with the
    actor and temperature all but frozen: Q on a grid of actions, and the closed-form fixed points
    Q(a) = r(a) + gamma * V of the Bellman equation for the mean policy (V = r(m) / (1 - gamma))
    and for the sampled one (V = E[r(a') - alpha log pi(a')] / (1 - gamma), by Monte Carlo)."""
    obs_space, act_space = gym.spaces.Box(-1, 1, (2,)), gym.spaces.Box(-1, 1, (1,))
    buf = ReplayBuffer.for_spaces(obs_space, act_space, BufferConfig(capacity=1000))
    s = np.array([0.3, -0.2], dtype=np.float32)
    rng = np.random.default_rng(0)
    for a in rng.uniform(-1, 1, (1000, 1)).astype(np.float32):
        buf.add(s, a, 0.0, s, False)
    gamma, alpha = 0.5, 1e-6
    config = SACConfig(gamma=gamma, tau=0.1, lr_critic=1e-3, lr_actor=1e-7, lr_alpha=1e-7, init_alpha=alpha, batch_size=128)
    agent = SAC(obs_space, act_space, config, SMALL, seed=0)

    def reward(a):
        return -((a - 0.5) ** 2)

    for _ in range(500):
        agent.update(buf.sample(128, rng), lambda batch: reward(batch.action[:, 0]))
    obs = agent.obs_to_tensors([s])
    grid = torch.linspace(-1, 1, 41)
    with torch.no_grad():
        mean = agent.actor(obs, deterministic=True)[0][0, 0]
        samples, logp = agent.actor(type(obs)(*(t.expand(100_000, *t.shape[1:]) for t in obs)), generator=torch.Generator().manual_seed(1))
        q = twin_mean(*agent.critic(type(obs)(*(t.expand(41, *t.shape[1:]) for t in obs)), grid[:, None]))
    mean_policy = reward(grid) + gamma * reward(mean) / (1 - gamma)
    sampled_policy = reward(grid) + gamma * (reward(samples[:, 0]).mean() - alpha * logp.mean()) / (1 - gamma)
    return q, mean_policy, sampled_policy


def test_critics_learn_the_soft_value_of_the_sampled_policy():
    """SAC's target bootstraps from a' ~ pi with its entropy term: the critics land on that policy's
    closed-form Bellman fixed point, not on the mean policy's."""
    q, mean_policy, sampled_policy = fitted_one_state_critic()
    rms = lambda x: torch.sqrt(torch.mean((q - x) ** 2)).item()  # noqa: E731
    assert rms(sampled_policy) < 0.1 < 0.2 < rms(mean_policy)  # the two fixed points lie about 0.27 apart here
