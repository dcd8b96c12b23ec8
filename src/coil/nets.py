"""The networks of COIL (AAAI-24), "Implementation Details" and Figure 2.

Every network reads the factored state through scaled dot-product attention (Vaswani et al. 2017):
the goal objects A and B are the queries, and all objects and the agent are keys and values: A and B
under key and value maps of their own, the other N - 2 objects and the agent under one shared map,
so the output is invariant to the order of the other objects and the same weights run on any N.
Heads on that encoder give the SAC actor and twin critic, the forward model
(COIL-Forward, Forward-Curiosity) and the entity-centric successor features (COIL-SF, SID). Plain
MLP encoders stand in for ordinary Box-observation environments.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from coil.buffer import Obs
from coil.config import NetConfig

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


def mlp(in_dim: int, hidden: int, out_dim: int, layers: int) -> nn.Sequential:
    """``layers`` hidden ReLU layers of width ``hidden``, then a linear output."""
    mods, d = [], in_dim
    for _ in range(layers):
        mods += [nn.Linear(d, hidden), nn.ReLU()]
        d = hidden
    mods.append(nn.Linear(d, out_dim))
    return nn.Sequential(*mods)


def polyak_update(params: list[torch.Tensor], target_params: list[torch.Tensor], tau: float) -> None:
    """target <- (1 - tau) * target + tau * params, for all tensors at once (target networks)."""
    with torch.no_grad():
        torch._foreach_lerp_(target_params, params, tau)


def adam(params, lr: float) -> torch.optim.Adam:
    """Adam with its fused kernel (one call for all parameters), where this build and device have it."""
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError):  # fused kernels missing for this device or build
        return torch.optim.Adam(params, lr=lr)


def egocentric(objects: torch.Tensor, agent: torch.Tensor) -> torch.Tensor:
    """Each object's row with its x, y (columns 0-1) relative to the agent's appended:
    (B, N, D), (B, Da) -> (B, N, D + 2)."""
    return torch.cat([objects, objects[..., :2] - agent[:, None, :2]], dim=-1)  # (B, N, D + 2)


class AttentionBlock(nn.Module):
    """Queries attend over keys/values, then a feed-forward layer; residuals and layer norms. The
    caller maps the tokens to keys and values (``SetEncoder``: ``kv``, shared by the other objects
    and the agent, or a goal object's own map)."""

    def __init__(self, hidden: int, heads: int):
        super().__init__()
        self.heads = heads
        self.q = nn.Linear(hidden, hidden)
        self.kv = nn.Linear(hidden, 2 * hidden)  # shared by every object but A and B: permutation invariance
        self.out = nn.Linear(hidden, hidden)
        self.norm1 = nn.LayerNorm(hidden)
        self.ff = mlp(hidden, hidden, hidden, 1)
        self.norm2 = nn.LayerNorm(hidden)

    def forward(self, query: torch.Tensor, kv: torch.Tensor) -> torch.Tensor:
        """(B, nq, H) queries, (B, nk, 2H) keys then values -> (B, nq, H)."""
        b, nq, h = query.shape
        nk, dh = kv.shape[1], h // self.heads
        q = self.q(query).view(b, nq, self.heads, dh)  # (B, nq, heads, dh)
        k, v = kv.view(b, nk, 2, self.heads, dh).unbind(2)  # 2x (B, nk, heads, dh)
        # scaled dot-product attention, written out with broadcasting: with 2 queries and a
        # handful of keys this beats batched matrix products and the fused kernels on the CPU
        scores = (q.unsqueeze(2) * k.unsqueeze(1)).sum(-1) / math.sqrt(dh)  # (B, nq, nk, heads)
        weights = scores.softmax(dim=2)  # (B, nq, nk, heads)
        a = (weights.unsqueeze(-1) * v.unsqueeze(1)).sum(2).reshape(b, nq, h)  # (B, nq, H)
        x = self.norm1(query + self.out(a))
        return self.norm2(x + self.ff(x))


def own_keys_values(goal_tokens: torch.Tensor, goal_kv: nn.Linear) -> torch.Tensor:
    """A's and B's keys and values, each from its own map: rows 0-2H of ``goal_kv``'s weight on A,
    the rest on B: (B, 2, H) -> (B, 2, 2H)."""
    h = goal_tokens.shape[-1]
    return torch.einsum("bkh,koh->bko", goal_tokens, goal_kv.weight.view(2, 2 * h, h)) + goal_kv.bias.view(2, 2 * h)


class SetEncoder(nn.Module):
    """Figure 2's encoder: o_A and o_B (with role embeddings) query every object and the agent.

    As the paper's "Implementation Details" say, the key and value maps are shared by the N - 2
    objects other than the goal objects (and the agent), while A and B have maps of their own, in
    every attention block: a map shared with A would put the other objects' positions in the same
    subspace as A's, and the readout of where A is would move with them (docs/results.md, "Where
    its failures were"). ``extra_dim`` inputs (e.g. the action, for critics and models) join the
    agent's token, so the attention can relate the action to the objects. With
    ``config.egocentric`` each object's input also holds its x, y minus the agent's (measured in
    docs/results.md). Output: (B, 2 * hidden), A's then B's."""

    def __init__(self, object_dim: int, agent_dim: int, extra_dim: int, config: NetConfig):
        super().__init__()
        h = config.hidden
        self.egocentric = config.egocentric
        object_dim += 2 * config.egocentric
        # one layer each: the attention's own projections follow, so a second linear layer here
        # would only be composed with them
        self.embed_object = nn.Sequential(nn.Linear(object_dim, h), nn.ReLU())
        self.embed_agent = nn.Sequential(nn.Linear(agent_dim + extra_dim, h), nn.ReLU())
        self.role = nn.Parameter(0.1 * torch.randn(3, h))  # A, B, any other object
        self.blocks = nn.ModuleList(AttentionBlock(h, config.heads) for _ in range(config.attention_layers))
        self.goal_kv = nn.ModuleList(nn.Linear(h, 4 * h) for _ in self.blocks)  # per block: A's key and value map, then B's
        self.out_dim = 2 * h

    def tokens(self, obs: Obs, extra: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """The embedded tokens: A's and B's (B, 2, H), then the other objects' and the agent's last
        (B, N - 1, H)."""
        objects, agent, goal = obs
        n, h = objects.shape[1], self.role.shape[1]
        if self.egocentric:
            objects = egocentric(objects, agent)  # (B, N, D + 2)
        # the objects in the order A, B, then the others (each in its own order): attention does not
        # depend on the order of its keys, so A's and B's maps apply to the first two tokens
        others = F.one_hot(goal, n).sum(1).argsort(dim=1, stable=True)[:, : n - 2]  # (B, N - 2)
        order = torch.cat([goal, others], dim=1)  # (B, N)
        objects = objects.gather(1, order.unsqueeze(-1).expand(-1, -1, objects.shape[-1]))
        tokens = self.embed_object(objects) + torch.cat([self.role[:2], self.role[2:].expand(n - 2, h)])  # (B, N, H)
        agent_in = agent if extra is None else torch.cat([agent, extra], dim=-1)  # (B, Da + E)
        agent_token = self.embed_agent(agent_in).unsqueeze(1)  # (B, 1, H)
        return tokens[:, :2], torch.cat([tokens[:, 2:], agent_token], dim=1)  # (B, 2, H), (B, N - 1, H)

    def forward(self, obs: Obs, extra: torch.Tensor | None = None) -> torch.Tensor:
        goal_tokens, shared = self.tokens(obs, extra)
        query = goal_tokens
        for block, goal_kv in zip(self.blocks, self.goal_kv):
            query = block(query, torch.cat([own_keys_values(goal_tokens, goal_kv), block.kv(shared)], dim=1))  # (B, 2, H)
        return query.flatten(1)  # (B, 2H)


class FlatEncoder(nn.Module):
    """For plain Box observations (stored as one 'object'): the inputs, concatenated."""

    def __init__(self, object_dim: int, agent_dim: int, extra_dim: int, num_objects: int = 1):
        super().__init__()
        self.out_dim = num_objects * object_dim + agent_dim + extra_dim

    def forward(self, obs: Obs, extra: torch.Tensor | None = None) -> torch.Tensor:
        parts = [obs.objects.flatten(1), obs.agent] + ([] if extra is None else [extra])
        return torch.cat(parts, dim=-1)  # (B, N*D + Da + E)


def make_encoder(kind: str, dims: tuple[int, int, int], extra_dim: int, config: NetConfig) -> nn.Module:
    """``kind`` 'set' (object observations) or 'mlp' (plain ones); dims = (N, D, Da)."""
    n, d, da = dims
    if kind == "set":
        return SetEncoder(d, da, extra_dim, config)
    if kind == "mlp":
        return FlatEncoder(d, da, extra_dim, n)
    raise ValueError(f"encoder kind must be 'set' or 'mlp', got {kind!r}")


def squashed_gaussian_log_prob(u: torch.Tensor, mu: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """log pi(tanh(u)) for u ~ N(mu, std): the Gaussian's log-density minus log|d tanh/du|
    (SAC, Haarnoja et al. 2018, appendix C), in the overflow-free form of Spinning Up."""
    gaussian = (-0.5 * ((u - mu) / log_std.exp()) ** 2 - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)  # (B,)
    correction = (2 * (math.log(2) - u - F.softplus(-2 * u))).sum(-1)  # (B,) log(1 - tanh(u)^2)
    return gaussian - correction


def by_holding(obs: Obs, column: int | None, free: nn.Module, holding: nn.Module | None, x: torch.Tensor) -> torch.Tensor:
    """``free(x)``, or ``holding(x)`` in the rows where the agent's ``column`` (its ``holding`` flag)
    is on: the heads of the actor and of each critic come in such pairs when the env's agent grabs
    (``holding_column``). The flag is one input among many of one smooth head, so "reach A" and
    "carry A to B" blended: the policy moved toward B before it held A, and stopped beside A; as
    two functions they share no weights (docs/results.md, "Separate heads for holding and not
    holding")."""
    if holding is None:
        return free(x)
    return torch.where(obs.agent[:, column : column + 1] > 0.5, holding(x), free(x))


class Actor(nn.Module):
    """The SAC policy pi(a | s, g): a tanh-squashed Gaussian over actions in [-1, 1], on an encoder
    of its own (the critics' encoding depends on the action: see ``TwinCritic``), trained by the
    actor's loss. With a ``holding_column``, a head while the agent holds nothing and one while it
    holds an object (:func:`by_holding`)."""

    def __init__(self, encoder: nn.Module, action_dim: int, config: NetConfig, holding_column: int | None = None):
        super().__init__()
        self.encoder = encoder
        self.holding_column = holding_column
        self.head = mlp(encoder.out_dim, config.hidden, 2 * action_dim, config.mlp_layers)
        self.head_holding = None if holding_column is None else mlp(encoder.out_dim, config.hidden, 2 * action_dim, config.mlp_layers)

    def distribution(self, obs: Obs) -> tuple[torch.Tensor, torch.Tensor]:
        out = by_holding(obs, self.holding_column, self.head, self.head_holding, self.encoder(obs))  # (B, 2A)
        mu, log_std = out.chunk(2, dim=-1)  # (B, A) each
        return mu, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)

    def forward(self, obs: Obs, deterministic: bool = False, generator: torch.Generator | None = None):
        """An action in [-1, 1] and its log-probability (None when deterministic)."""
        mu, log_std = self.distribution(obs)
        if deterministic:
            return torch.tanh(mu), None
        eps = torch.randn(mu.shape, generator=generator, device=mu.device, dtype=mu.dtype)  # (B, A)
        u = mu + log_std.exp() * eps  # reparameterised sample
        return torch.tanh(u), squashed_gaussian_log_prob(u, mu, log_std)


class TwinCritic(nn.Module):
    """Q1(s, a, g), Q2(s, a, g) (twin critics, Fujimoto et al. 2018; ``sac.twin_mean`` combines
    them): two heads on one encoder whose agent token holds the action (``SetEncoder``'s
    ``extra_dim``), and that read the action again beside its output. Whether an action steps into
    a box's reach is a relation between the action and the box's offset from the cursor, which the
    attention can compute; with the action in the heads only, the critics' Q barely depended on the
    action where the policy parked beside A, and the simulator oracle grabbed less
    (docs/results.md, "The action in the critics' attention"). With a ``holding_column``, each
    head has a twin read while the agent holds an object (:func:`by_holding`)."""

    def __init__(self, encoder: nn.Module, action_dim: int, config: NetConfig, holding_column: int | None = None):
        super().__init__()
        self.encoder = encoder  # built with extra_dim = action_dim
        self.holding_column = holding_column
        d = encoder.out_dim + action_dim
        self.q1 = mlp(d, config.hidden, 1, config.mlp_layers)
        self.q2 = mlp(d, config.hidden, 1, config.mlp_layers)
        grabs = holding_column is not None
        self.q1_holding = mlp(d, config.hidden, 1, config.mlp_layers) if grabs else None
        self.q2_holding = mlp(d, config.hidden, 1, config.mlp_layers) if grabs else None

    def forward(self, obs: Obs, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.cat([self.encoder(obs, action), action], dim=-1)  # (B, F + A)
        q1 = by_holding(obs, self.holding_column, self.q1, self.q1_holding, x)  # (B, 1)
        q2 = by_holding(obs, self.holding_column, self.q2, self.q2_holding, x)
        return q1.squeeze(-1), q2.squeeze(-1)  # (B,) each


class ForwardModel(nn.Module):
    """f(s, a, g) -> o_A': object A's next state, predicted as o_A plus a learned change.

    COIL-Forward (eq. 1) evaluates it with o_B replaced by a counterfactual; Forward-Curiosity
    uses its prediction error."""

    def __init__(self, encoder: nn.Module, action_dim: int, object_dim: int, config: NetConfig):
        super().__init__()
        self.encoder = encoder
        self.head = mlp(encoder.out_dim + action_dim, config.hidden, object_dim, config.mlp_layers)

    def forward(self, obs: Obs, action: torch.Tensor) -> torch.Tensor:
        rows = torch.arange(obs.objects.shape[0], device=obs.objects.device)
        o_a = obs.objects[rows, obs.goal[:, 0]]  # (B, D)
        features = self.encoder(obs, action)  # (B, F)
        return o_a + self.head(torch.cat([features, action], dim=-1))  # (B, D)


class SuccessorFeatures(nn.Module):
    """Psi_A(s, a, g) in R^d, the entity-centric successor features of eqs. 3-4 (COIL-SF, SID)."""

    def __init__(self, encoder: nn.Module, action_dim: int, sf_dim: int, config: NetConfig):
        super().__init__()
        self.encoder = encoder
        self.head = mlp(encoder.out_dim + action_dim, config.hidden, sf_dim, config.mlp_layers)

    def forward(self, obs: Obs, action: torch.Tensor) -> torch.Tensor:
        features = self.encoder(obs, action)  # (B, F)
        return self.head(torch.cat([features, action], dim=-1))  # (B, d)
