"""Goal-conditioned SAC: reproducibility, the losses against closed forms, checkpoints, configs."""

from __future__ import annotations

import io

import gymnasium as gym
import numpy as np
import pytest
import torch

import coil  # noqa: F401
import coil.sac
from coil.buffer import ReplayBuffer
from coil.config import BufferConfig, NetConfig, SACConfig
from coil.sac import SAC, colored_noise, compute_loss_pi, compute_loss_q, n_step_return, polyak_update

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


@pytest.mark.parametrize("env_id", ["coil/StackingBox-v0", "Pendulum-v1"])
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
    env, buf = collect("coil/StackingBox-v0", 2000, num_objects=3)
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


class ActionReward:
    """A reward that is a known function of the action: -(a0 - 0.5)^2 - (a1 + 0.3)^2 (env units)."""

    of_state_action = True

    def raw_state_action(self, obs, action, next_objects=None):
        return -((action[:, 0] - 0.5) ** 2) - (action[:, 1] + 0.3) ** 2

    def scaled(self, r):
        return r

    def __call__(self, batch):
        return self.raw_state_action(batch.obs, batch.action)


def test_model_reward_leaves_the_critics_the_rest_and_the_actor_follows_the_rewards_gradient():
    """SACConfig.model_reward with gamma = 0: Q is the reward alone, so the critics learn 0 and the
    actor's deterministic action goes to the reward's maximum, through the reward's own gradient."""
    env, buf = collect("coil/StackingBox-v0", 1000, num_objects=3)
    config = SACConfig(gamma=0.0, model_reward=True, init_alpha=1e-3, lr_alpha=1e-7, lr_actor=3e-3)
    agent = SAC(env.observation_space, env.action_space, config, SMALL, seed=0)
    rng = np.random.default_rng(0)
    for _ in range(300):
        agent.update(buf.sample(128, rng), ActionReward())
    batch = buf.sample(256, rng)
    with torch.no_grad():
        q1, q2 = agent.critic(batch.obs, agent.to_unit_action(batch.action))
        action, _ = agent.actor(agent.actor_encoder(batch.obs), deterministic=True)
    assert q1.abs().max() < 0.05 and q2.abs().max() < 0.05
    np.testing.assert_allclose(action[:, :2].mean(0).numpy(), [0.5, -0.3], atol=0.05)
    with pytest.raises(ValueError, match="function of \\(s, a\\)"):
        agent.update(batch, lambda b: b.reward)  # a reward that needs the observed next state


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


@pytest.mark.parametrize("beta", [0.0, 1.0, 2.0])
def test_colored_noise_has_the_asked_spectrum_and_unit_variance(beta):
    x = colored_noise(beta, 2, 256, np.random.default_rng(0))
    assert x.shape == (256, 2)
    np.testing.assert_allclose(x.mean(axis=0), 0.0, atol=1e-9)
    np.testing.assert_allclose(x.std(axis=0), 1.0, rtol=1e-9)
    # the oracle: the slope of the averaged periodogram in log-log axes is -beta
    rng = np.random.default_rng(1)
    power = np.mean([np.abs(np.fft.rfft(colored_noise(beta, 1, 256, rng)[:, 0])) ** 2 for _ in range(400)], axis=0)
    freqs = np.fft.rfftfreq(256)
    slope = np.polyfit(np.log(freqs[1:]), np.log(power[1:]), 1)[0]
    assert slope == pytest.approx(-beta, abs=0.1)
    np.testing.assert_array_equal(x, colored_noise(beta, 2, 256, np.random.default_rng(0)))


def test_given_noise_replaces_the_policys_own_draw():
    env = gym.make("Pendulum-v1")
    agent = SAC(env.observation_space, env.action_space, SACConfig(), SMALL, seed=0)
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(agent.act(obs, noise=np.zeros(1)), agent.act(obs, deterministic=True), rtol=1e-6)
    mu, log_std = agent.actor.distribution(agent.actor_encoder(agent.obs_to_tensors(obs)))
    u = mu + log_std.exp() * 3.0
    np.testing.assert_allclose(agent.act(obs, noise=np.array([3.0])), 2.0 * torch.tanh(u)[0].detach().numpy(), rtol=1e-5)


def test_n_step_return_is_the_discounted_sum_over_the_valid_steps():
    rewards = torch.tensor([[1.0, 2.0, 3.0], [1.0, 2.0, 3.0], [5.0, 7.0, 9.0]])
    valid = torch.tensor([[True, True, True], [True, False, False], [True, True, False]])
    ret, discount, last = n_step_return(rewards, valid, 0.9)
    torch.testing.assert_close(ret, torch.tensor([1 + 0.9 * 2 + 0.81 * 3, 1.0, 5 + 0.9 * 7]))
    torch.testing.assert_close(discount, torch.tensor([0.9**3, 0.9, 0.81]))
    assert last.tolist() == [2, 0, 1]


def test_one_step_sequences_update_exactly_as_plain_batches():
    env, buf = collect("coil/StackingBox-v0", 300)
    a = SAC(env.observation_space, env.action_space, SACConfig(batch_size=32), SMALL, seed=0)
    b = SAC(env.observation_space, env.action_space, SACConfig(batch_size=32), SMALL, seed=0)
    for k in range(3):
        batch = buf.sample(32, np.random.default_rng(k))
        sequences, valid = buf.sample_sequences(32, 1, np.random.default_rng(k))
        a.update(batch)
        b.update(sequences, valid=valid)
    torch.testing.assert_close(params(a), params(b), rtol=0, atol=0)


def test_an_n_step_target_bootstraps_after_the_last_valid_step(monkeypatch):
    env, buf = collect("coil/StackingBox-v0", 300)
    agent = SAC(env.observation_space, env.action_space, SACConfig(batch_size=16, gamma=0.9), SMALL, seed=0)
    batch, valid = buf.sample_sequences(16, 3, np.random.default_rng(0))
    rewards = torch.rand(3 * 16)
    captured = {}

    def spy(*args):
        captured["args"] = args
        return compute_loss_q(*args)

    monkeypatch.setattr(coil.sac, "compute_loss_q", spy)
    agent.update(batch, lambda b: rewards, valid)
    first, ret, gamma, last = (captured["args"][i] for i in (4, 5, 7, 9))  # batch, reward, gamma, last
    r = rewards.view(3, 16).T
    for j in range(16):  # a plain loop over each sequence as the oracle
        m = int(valid[j].sum())
        assert float(ret[j]) == pytest.approx(sum(0.9**i * float(r[j, i]) for i in range(m)), rel=1e-5)
        assert float(gamma[j]) == pytest.approx(0.9**m, rel=1e-5)
        torch.testing.assert_close(last.next_objects[j], batch.next_objects[(m - 1) * 16 + j])
        torch.testing.assert_close(first.objects[j], batch.objects[j])


def test_state_dict_round_trip_continues_identically():
    env, buf = collect("coil/StackingBox-v0", 300)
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


def test_an_actor_with_its_own_encoder_trains_it_and_leaves_the_critics_to_theirs():
    env, buf = collect("coil/StackingBox-v0", 300)
    net = NetConfig(hidden=16, heads=2, actor_encoder="own")
    agent = SAC(env.observation_space, env.action_space, SACConfig(batch_size=32), net, seed=0)
    own = [p.detach().clone() for p in agent.actor.encoder.parameters()]
    critic_encoder = [p.detach().clone() for p in agent.critic.encoder.parameters()]
    batch = buf.sample(32, np.random.default_rng(0))
    # the policy loss alone moves the actor's encoder and not the critics'
    _, features, _ = compute_loss_q(agent.critic, agent.critic_target, agent.actor, agent.actor_encoder, batch._replace(action=agent.to_unit_action(batch.action)), batch.reward, agent.alpha, 0.9)
    loss_pi, _ = compute_loss_pi(agent.actor, agent.critic, agent.actor.encoder(batch.obs), features, agent.alpha)
    loss_pi.backward(inputs=agent.actor_params)
    assert all(p.grad is not None for p in agent.actor.encoder.parameters())
    assert all(p.grad is None for p in agent.critic.encoder.parameters())
    agent.update(batch)
    assert any(not torch.equal(p, q) for p, q in zip(agent.actor.encoder.parameters(), own))
    assert any(not torch.equal(p, q) for p, q in zip(agent.critic.encoder.parameters(), critic_encoder))
    assert "encoder.embed_object.0.weight" in agent.state_dict()["actor"]  # checkpointed with the actor


def test_sac_runs_on_magnetic_blocks_observations():
    env, buf = collect("coil/MagneticBlocks-v0", 200)
    agent = SAC(env.observation_space, env.action_space, SACConfig(batch_size=16), SMALL, seed=0)
    info = agent.update(buf.sample(16, np.random.default_rng(0)))
    assert all(torch.isfinite(torch.as_tensor(v)).all() for v in info.values())  # td_error is per row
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


class CliffCritic(torch.nn.Module):
    """A tent, Q(a) = a up to its peak at a = 0.5 and falling twenty times as steeply after it, the
    same for every state: a wide policy's expected Q is highest with its mean left of the peak."""

    def heads(self, features, action):
        d = action[:, 0] - 0.5
        q = torch.where(d < 0, d, -20 * d)
        return q, q + 1.0  # the min is the first head


def fitted_mean(mean_q_weight: float) -> float:
    torch.manual_seed(0)
    actor = coil.sac.Actor(4, 1, NetConfig(hidden=16, mlp_layers=2))
    features = torch.ones(16, 4)
    opt = torch.optim.Adam(actor.parameters(), lr=1e-2)
    generator = torch.Generator().manual_seed(0)
    for _ in range(400):
        loss, _ = compute_loss_pi(actor, CliffCritic(), features, features, torch.tensor(0.5), generator, mean_q_weight=mean_q_weight)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return actor(features[:1], deterministic=True)[0].item()


def test_the_mean_q_term_moves_the_policys_mean_onto_the_critics_best_action():
    plain, pulled = fitted_mean(0.0), fitted_mean(100.0)
    assert plain < 0.3  # SAC alone keeps its wide policy's mean off the cliff
    assert abs(pulled - 0.5) < 0.05 < abs(plain - 0.5)


def fitted_one_state_critic(target_action: str) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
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
    config = SACConfig(gamma=gamma, tau=0.1, lr_critic=1e-3, lr_actor=1e-7, lr_alpha=1e-7, init_alpha=alpha, batch_size=128, target_action=target_action)
    agent = SAC(obs_space, act_space, config, SMALL, seed=0)

    def reward(a):
        return -((a - 0.5) ** 2)

    for _ in range(500):
        agent.update(buf.sample(128, rng), lambda batch: reward(batch.action[:, 0]))
    obs = agent.obs_to_tensors(s)
    grid = torch.linspace(-1, 1, 41)
    with torch.no_grad():
        features = agent.actor_encoder(obs)
        mean = agent.actor(features, deterministic=True)[0][0, 0]
        samples, logp = agent.actor(features.expand(100_000, -1), generator=torch.Generator().manual_seed(1))
        q = torch.min(*agent.critic(type(obs)(*(t.expand(41, *t.shape[1:]) for t in obs)), grid[:, None]))
    mean_policy = reward(grid) + gamma * reward(mean) / (1 - gamma)
    sampled_policy = reward(grid) + gamma * (reward(samples[:, 0]).mean() - alpha * logp.mean()) / (1 - gamma)
    return q, mean_policy, sampled_policy


@pytest.mark.parametrize("target_action", ["sampled", "mean"])
def test_critics_learn_the_value_of_the_policy_their_target_bootstraps_from(target_action):
    q, mean_policy, sampled_policy = fitted_one_state_critic(target_action)
    own, other = (mean_policy, sampled_policy) if target_action == "mean" else (sampled_policy, mean_policy)
    rms = lambda x: torch.sqrt(torch.mean((q - x) ** 2)).item()  # noqa: E731
    assert rms(own) < 0.1 < 0.2 < rms(other)  # the two fixed points lie about 0.27 apart here
