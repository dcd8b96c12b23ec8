"""The set-attention networks: permutation invariance, any number of objects, goal order, and the
squashed Gaussian against torch.distributions."""

from __future__ import annotations


import pytest
import torch
from torch.distributions import Normal, TransformedDistribution
from torch.distributions.transforms import TanhTransform

from coil.config import NetConfig
from coil.buffer import Obs
from coil.nets import Actor, FlatEncoder, ForwardModel, SetEncoder, SuccessorFeatures, TwinCritic, egocentric, squashed_gaussian_log_prob

D, DA, ACT = 9, 8, 4
CFG = NetConfig(hidden=32, heads=4, attention_layers=2, mlp_layers=2)


def random_obs(b: int, n: int, seed: int = 0) -> Obs:
    g = torch.Generator().manual_seed(seed)
    objects = torch.randn(b, n, D, generator=g)
    agent = torch.randn(b, DA, generator=g)
    a = torch.randint(0, n, (b,), generator=g)
    b_ = (a + torch.randint(1, n, (b,), generator=g)) % n  # different from a
    return Obs(objects, agent, torch.stack([a, b_], dim=1))


def all_networks():
    torch.manual_seed(0)

    def enc(extra=0):
        return SetEncoder(D, DA, extra, CFG)

    action = torch.randn(5, ACT)
    actor = Actor(enc(), ACT, CFG)
    critic = TwinCritic(enc(ACT), ACT, CFG)
    forward = ForwardModel(enc(ACT), ACT, D, CFG)
    sf = SuccessorFeatures(enc(ACT), ACT, D, CFG)
    return {
        "actor": lambda obs: actor(obs, deterministic=True)[0],
        "actor_std": lambda obs: actor.distribution(obs)[1],
        "critic": lambda obs: torch.stack(critic(obs, action[: obs.objects.shape[0]])),
        "forward": lambda obs: forward(obs, action[: obs.objects.shape[0]]),
        "sf": lambda obs: sf(obs, action[: obs.objects.shape[0]]),
    }


def permute_others(obs: Obs, seed: int) -> Obs:
    """Shuffle every object but A and B, keeping (A, B) pointing at the same objects."""
    g = torch.Generator().manual_seed(seed)
    objects, goals = [], []
    for o, (a, b) in zip(obs.objects, obs.goal.tolist()):
        perm = torch.randperm(o.shape[0], generator=g)
        objects.append(o[perm])
        inverse = torch.argsort(perm)
        goals.append([int(inverse[a]), int(inverse[b])])
    return Obs(torch.stack(objects), obs.agent, torch.tensor(goals))


@pytest.mark.parametrize("name", ["actor", "actor_std", "critic", "forward", "sf"])
def test_outputs_do_not_depend_on_the_order_of_the_objects(name):
    net = all_networks()[name]
    obs = random_obs(5, 6)
    with torch.no_grad():
        expected = net(obs)
        for seed in range(3):
            torch.testing.assert_close(net(permute_others(obs, seed)), expected, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("name", ["actor", "critic", "forward", "sf"])
def test_the_same_weights_run_on_2_to_8_objects(name):
    net = all_networks()[name]
    with torch.no_grad():
        shapes = {n: net(random_obs(5, n, seed=n)).shape for n in (2, 4, 6, 8)}
    assert len(set(shapes.values())) == 1


@pytest.mark.parametrize("name", ["actor", "critic", "forward", "sf"])
def test_swapping_a_and_b_changes_the_output(name):
    net = all_networks()[name]
    obs = random_obs(5, 4)
    swapped = Obs(obs.objects, obs.agent, obs.goal.flip(1))
    with torch.no_grad():
        assert (net(obs) - net(swapped)).abs().max() > 1e-4


def test_other_objects_do_change_the_output():
    """Invariant to their order, but not blind to them."""
    net = all_networks()["critic"]
    obs = random_obs(5, 4)
    moved = obs.objects.clone()
    for k, (a, b) in enumerate(obs.goal.tolist()):
        other = next(i for i in range(4) if i not in (a, b))
        moved[k, other] += 1.0
    with torch.no_grad():
        assert (net(obs) - net(Obs(moved, obs.agent, obs.goal))).abs().min() > 1e-6


def reference_encoding(enc: SetEncoder, obs: Obs) -> torch.Tensor:
    """SetEncoder written out token by token: A's and B's keys and values from their own maps, every
    other object's and the agent's from the block's shared one."""
    h, out = enc.role.shape[1], []
    for objects, agent, (a, b) in zip(obs.objects, obs.agent, obs.goal.tolist()):
        objects = torch.cat([objects, objects[:, :2] - agent[:2]], dim=-1) if enc.egocentric else objects
        tokens = [enc.embed_object(o) + enc.role[0 if i == a else 1 if i == b else 2] for i, o in enumerate(objects)]
        query = torch.stack([tokens[a], tokens[b]])[None]  # (1, 2, H)
        for block, goal_kv in zip(enc.blocks, enc.goal_kv):
            own_a, own_b = goal_kv(tokens[a])[: 2 * h], goal_kv(tokens[b])[2 * h :]
            kv = [own_a if i == a else own_b if i == b else block.kv(t) for i, t in enumerate(tokens)]
            kv.append(block.kv(enc.embed_agent(agent)))
            query = block(query, torch.stack(kv)[None])
        out.append(query.flatten())
    return torch.stack(out)


def test_goal_objects_have_key_and_value_maps_of_their_own():
    """The paper: key and value parameters shared by the N - 2 objects other than the goal objects."""
    torch.manual_seed(0)
    enc = SetEncoder(D, DA, 0, CFG)
    obs = random_obs(6, 5)
    with torch.no_grad():
        torch.testing.assert_close(enc(obs), reference_encoding(enc, obs), atol=1e-5, rtol=1e-5)
        before = enc(obs)
        for goal_kv in enc.goal_kv:
            goal_kv.weight[: 2 * CFG.hidden] += 0.5  # A's map only
        assert (enc(obs) - before).abs().amax(1).min() > 1e-6  # every encoding reads it
        torch.testing.assert_close(enc(obs), reference_encoding(enc, obs), atol=1e-5, rtol=1e-5)


def test_squashed_gaussian_log_prob_matches_torch_distributions():
    g = torch.Generator().manual_seed(0)
    mu = torch.randn(64, 3, generator=g) * 2
    log_std = torch.randn(64, 3, generator=g).clamp(-3, 1)
    u = mu + log_std.exp() * torch.randn(64, 3, generator=g)
    reference = TransformedDistribution(Normal(mu, log_std.exp()), [TanhTransform()])
    a = torch.tanh(u).clamp(-1 + 1e-6, 1 - 1e-6)
    expected = reference.log_prob(a).sum(-1)
    ok = torch.tanh(u).abs() < 0.999  # where atanh(tanh(u)) is still exact in float32
    torch.testing.assert_close(squashed_gaussian_log_prob(u, mu, log_std)[ok.all(-1)], expected[ok.all(-1)], atol=2e-3, rtol=1e-4)
    assert ok.all(-1).sum() > 32


def test_actor_samples_lie_in_the_unit_box_and_are_reproducible():
    torch.manual_seed(0)
    actor = Actor(SetEncoder(D, DA, 0, CFG), ACT, CFG)
    obs = random_obs(16, 4)
    a1, logp1 = actor(obs, generator=torch.Generator().manual_seed(3))
    a2, logp2 = actor(obs, generator=torch.Generator().manual_seed(3))
    assert a1.shape == (16, ACT) and logp1.shape == (16,)
    assert a1.abs().max() <= 1.0
    torch.testing.assert_close(a1, a2)
    torch.testing.assert_close(logp1, logp2)


def test_flat_encoder_for_plain_observations():
    enc = FlatEncoder(3, 0, 1)
    obs = Obs(torch.randn(5, 1, 3), torch.zeros(5, 0), torch.zeros(5, 2, dtype=torch.long))
    out = enc(obs, torch.ones(5, 1))
    assert out.shape == (5, 4) and enc.out_dim == 4
    torch.testing.assert_close(out[:, :3], obs.objects[:, 0])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"hidden": 30, "heads": 4}, "divide"),
        ({"hidden": 0}, "hidden"),
        ({"attention_layers": 0}, "attention_layers"),
        ({"mlp_layers": 1.5}, "integer"),
    ],
)
def test_net_config_is_validated(kwargs, match):
    with pytest.raises(ValueError, match=match):
        NetConfig(**kwargs)


def test_egocentric_columns_are_x_y_minus_the_agents():
    objects = torch.tensor([[[1.0, 2.0, 7.0], [4.0, -1.0, 8.0], [0.5, 0.5, 9.0]]])  # (1, 3, 3): x, y, something
    agent = torch.tensor([[1.0, 1.0, 5.0]])
    expected = torch.tensor([[1.0, 2.0, 7.0, 0.0, 1.0], [4.0, -1.0, 8.0, 3.0, -2.0], [0.5, 0.5, 9.0, -0.5, -0.5]])
    torch.testing.assert_close(egocentric(objects, agent)[0], expected)
