"""Intrinsic rewards of COIL (AAAI-24) and its baselines, as pure functions and the modules that
learn their models.

- COIL-Forward, "Learning Interaction Skills with Counterfactual Forward Model" (eq. 1 and the
  reward after it): ||o_A' - f(s~, a)||^2, with s~ the state whose o_B is a counterfactual sample.
- COIL-SF, "... with Counterfactual Successor Features" (eqs. 2-5): ||Psi_A(s, a) - Psi_A(s~, a)||^2,
  Psi_A learned by TD with cumulant phi(o_A) = o_A under the current goal-conditioned policy.
- The simulator oracle: the same counterfactual, computed exactly by the simulator (an upper bound).
- Baselines ("Baselines"): Sparse-GT (the env's reward), Forward-Curiosity ||o_A' - f(s, a)||^2,
  SID ||Psi(s') - Psi(s)||^2 (successor feature control, Zhang et al. 2019), RND
  ||f_random(o_A') - f(o_A')||^2 (Burda et al. 2019); and ``extrinsic`` for ordinary tasks.

Every reward module has ``update(batch) -> metrics`` (one step of its own model) and
``__call__(batch) -> (B,)`` (the reward SAC optimises, normalised by a running scale).
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable

import numpy as np
import torch
from torch import nn

from coil.buffer import Batch, Obs, ReplayBuffer, object_columns
from coil.config import METHODS, NetConfig, RewardConfig
from coil.nets import ForwardModel, SuccessorFeatures, make_encoder, mlp, polyak_update


def gather_object(objects: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """objects (B, N, D), index (B,) -> the indexed object of each row (B, D)."""
    return objects.gather(1, index.view(-1, 1, 1).expand(-1, 1, objects.shape[-1])).squeeze(1)


def intervene(objects: torch.Tensor, index: torch.Tensor, o_cf: torch.Tensor) -> torch.Tensor:
    """Replace object ``index`` of each state by each of K counterfactual states.

    objects (B, N, D), index (B,), o_cf (B, K, D) -> (B, K, N, D)."""
    b, k = o_cf.shape[:2]
    out = objects.unsqueeze(1).repeat(1, k, 1, 1)  # (B, K, N, D)
    rows = torch.arange(b, device=objects.device)
    out[rows, :, index] = o_cf  # (B, K, D) into object ``index`` of every copy
    return out


def settle(objects_cf: torch.Tensor, objects: torch.Tensor, index: torch.Tensor, z: int, held: int | None) -> torch.Tensor:
    """With B moved away, what rested on it drops by B's level + 1, and B itself lands on the floor,
    as the simulator's intervention has it (``StackingBoxEnv.intervene``). A stacked object sits at
    its support's x, y, so B's stack is what shares B's x, y at a higher level and is not held.

    objects_cf (B, K, N, D) from :func:`intervene`, objects (B, N, D) the factual ones -> (B, K, N, D)."""
    o_b = gather_object(objects, index)  # (B, D)
    same_xy = ((objects[..., :2] - o_b[:, None, :2]).abs() < 1e-3).all(-1)  # (B, N)
    above = same_xy & (objects[..., z] > o_b[:, None, z] + 0.5)
    if held is not None:
        above &= objects[..., held] < 0.5
    rows = torch.arange(len(index), device=objects.device)
    moved = ~(objects_cf[rows, :, index] == o_b.unsqueeze(1)).all(-1)  # (B, K): a held B stays put
    out = objects_cf.clone()
    out[..., z] -= (moved.unsqueeze(-1) & above.unsqueeze(1)) * (o_b[:, None, None, z] + 1.0)  # (B, K, N)
    out[rows, :, index, z] = torch.where(moved, 0.0, o_b[:, None, z])
    return out


def counterfactual_objects(buffer: ReplayBuffer, objects: torch.Tensor, goal: torch.Tensor, k: int, rng, next_objects: torch.Tensor | None = None) -> torch.Tensor:
    """The K counterfactual states of each row, B (``goal[:, 1]``) replaced by the buffer's
    intervention (and, with ``BufferConfig.settle``, the stack on B dropped): (B, N, D) -> (B, K, N, D).
    ``next_objects`` (the states after the step) tell where the agent grabs B at this step."""
    index = goal[:, 1]
    o_b_next = None if next_objects is None else gather_object(next_objects, index)
    o_cf = buffer.counterfactual(gather_object(objects, index), k, rng, o_b_next=o_b_next)  # (B, K, D)
    out = intervene(objects, index, o_cf)
    if buffer.config.settle and buffer.z_column is not None:
        out = settle(out, objects, index, buffer.z_column, buffer.held_column)
    return out


def coil_forward_reward(o_a_next: torch.Tensor, pred_cf: torch.Tensor) -> torch.Tensor:
    """The reward after eq. 1, ||o_A' - f(s~, a)||^2 averaged over K counterfactuals:
    (B, D), (B, K, D) -> (B,)."""
    return ((o_a_next.unsqueeze(1) - pred_cf) ** 2).sum(-1).mean(1)


def coil_sf_reward(psi: torch.Tensor, psi_cf: torch.Tensor) -> torch.Tensor:
    """Eq. 5, ||Psi_A(s, a) - Psi_A(s~, a)||^2 averaged over K: (B, d), (B, K, d) -> (B,)."""
    return ((psi.unsqueeze(1) - psi_cf) ** 2).sum(-1).mean(1)


def prediction_error(target: torch.Tensor, prediction: torch.Tensor) -> torch.Tensor:
    """||target - prediction||^2 per row: Forward-Curiosity, SID and RND rewards. (B, d) -> (B,)."""
    return ((target - prediction) ** 2).sum(-1)


def sf_td_target(phi: torch.Tensor, psi_next: torch.Tensor, done: torch.Tensor, gamma: float) -> torch.Tensor:
    """Successor-feature TD target (eq. 4): phi(o_A) + gamma (1 - done) Psi_target(s', a'). (B, d) -> (B, d)."""
    return phi + gamma * (1.0 - done).unsqueeze(-1) * psi_next


class RunningScale(nn.Module):
    """Divides rewards by a running root-mean-square, so every method's reward is of order 1 and
    one set of SAC settings serves all of them."""

    def __init__(self, momentum: float, eps: float = 1e-8):
        super().__init__()
        self.momentum, self.eps = momentum, eps
        self.register_buffer("mean_square", torch.tensor(0.0))
        self.register_buffer("count", torch.tensor(0))

    def forward(self, r: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            m = (r.detach() ** 2).mean()
            # torch.where, not an if on a tensor: no wait for the device at every reward
            self.mean_square.copy_(torch.where(self.count == 0, m, (1 - self.momentum) * self.mean_square + self.momentum * m))
            self.count += 1
        return r / (self.mean_square.sqrt() + self.eps)


def _repeat_obs(obs: Obs, objects_cf: torch.Tensor) -> Obs:
    """The K counterfactual states as one batch: objects_cf (B, K, N, D) -> Obs of B*K rows."""
    b, k = objects_cf.shape[:2]
    return Obs(
        objects_cf.flatten(0, 1),  # (B*K, N, D)
        obs.agent.repeat_interleave(k, 0),  # (B*K, Da)
        obs.goal.repeat_interleave(k, 0),  # (B*K, 2)
    )


def counterfactual_outputs(net: nn.Module, buffer: ReplayBuffer, obs: Obs, action: torch.Tensor, k: int, rng, next_objects: torch.Tensor | None = None) -> torch.Tensor:
    """``net(s~, a)`` for K counterfactual states s~ of each row (B drawn by ``buffer``'s
    intervention, see :func:`counterfactual_objects`): the forward model's or the successor
    features' outputs, (B, K, d)."""
    obs_cf = _repeat_obs(obs, counterfactual_objects(buffer, obs.objects, obs.goal, k, rng, next_objects))
    return net(obs_cf, action.repeat_interleave(k, 0)).view(len(action), k, -1)


def counterfactual_rows(buffer: ReplayBuffer, obs: dict, k: int, rng: np.random.Generator, goal: tuple[int, int] | None = None) -> np.ndarray:
    """K states for B, for the oracle, drawn as the learned rewards draw them
    (:meth:`ReplayBuffer.counterfactual`), or from the current observation's objects while the
    buffer is empty. B is ``goal``'s (default: the observation's own goal). (K, D)"""
    objects = np.asarray(obs["objects"], dtype=np.float32)
    if not len(buffer):
        return objects[rng.integers(0, len(objects), k)]
    b = int((obs["goal"] if goal is None else goal)[1])
    o = torch.as_tensor(objects, device=buffer.device)
    return buffer.counterfactual(o[b : b + 1], k, rng)[0].cpu().numpy()


def oracle_reward(scratch_env, state: dict, action, next_obs: dict, a: int, b: int, o_b_cf: np.ndarray, move_held: bool = False) -> float:
    """The simulator's counterfactual reward (the ground truth the learned rewards estimate):
    from snapshot ``state``, put B at each of the K object rows ``o_b_cf`` (K, D), step a scratch
    copy of the env with the same ``action``, and average ||o_A' - o_A'(B elsewhere)||^2. A B held
    before or after the step is not moved (see :meth:`ReplayBuffer.counterfactual`; ``move_held``
    moves it): its reward is 0."""
    names = object_columns(scratch_env)
    held_next = "held" in names and next_obs["objects"][b][names.index("held")] > 0.5
    if (state.get("held") == b or held_next) and not move_held:
        return 0.0
    env = scratch_env.unwrapped
    o_a_next = np.asarray(next_obs["objects"][a], dtype=np.float64)
    total = 0.0
    for row in o_b_cf:
        env.set_state(env.intervene(state, b, row))
        obs_cf = env.step(action)[0]
        total += float(((o_a_next - obs_cf["objects"][a]) ** 2).sum())
    return total / len(o_b_cf)


def oracle_table(scratch_env, buffer: ReplayBuffer, state: dict, action, obs: dict, next_obs: dict, k: int, rng: np.random.Generator, move_held: bool = False) -> np.ndarray:
    """:func:`oracle_reward` for every goal (A, B), A != B, of the transition from ``obs`` (snapshot
    ``state``) to ``next_obs``, each pair with its own K states of B (:func:`counterfactual_rows`):
    (N, N) float32, row A, column B, zero diagonal. Stored with the transition, it gives a
    relabelled goal its exact reward too."""
    n = len(obs["objects"])
    table = np.zeros((n, n), dtype=np.float32)
    for a in range(n):
        for b in range(n):
            if a != b:
                rows = counterfactual_rows(buffer, obs, k, rng, goal=(a, b))
                table[a, b] = oracle_reward(scratch_env, state, action, next_obs, a, b, rows, move_held)
    return table


class RewardModule(nn.Module):
    """Base: the normalisation, an optimiser for the module's own model, the two entry points."""

    def __init__(self, config: RewardConfig):
        super().__init__()
        self.config = config
        self.scale = RunningScale(config.norm_momentum)
        self.optimizer = None  # set by modules that learn a model

    def _make_optimizer(self) -> None:
        params = [p for p in self.parameters() if p.requires_grad]
        # plain Adam, not fused: the fused kernel orders its float operations otherwise, and seeded runs
        # would no longer repeat those of earlier versions (docs/benchmarks.md, "Training speed")
        self.optimizer = torch.optim.Adam(params, lr=self.config.lr) if params else None

    def raw(self, batch: Batch) -> torch.Tensor:
        """The reward before normalisation: (B,)."""
        raise NotImplementedError

    def loss(self, batch: Batch) -> torch.Tensor | None:
        return None

    def update(self, batch: Batch) -> dict[str, torch.Tensor]:
        """One step of the reward's own model on ``batch`` (nothing for rewards without one)."""
        loss = self.loss(batch)
        if loss is None:
            return {}
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        return {"model_loss": loss.detach()}

    @torch.no_grad()
    def forward(self, batch: Batch) -> torch.Tensor:
        r = self.raw(batch)
        return self.scale(r) if self.config.normalize else r


class Extrinsic(RewardModule):
    """The environment's own reward: Sparse-GT on coil's envs (1 while A and B interact)."""

    def raw(self, batch):
        return batch.reward


class ForwardReward(RewardModule):
    """A forward model of o_A' and one of two rewards from it:

    ``counterfactual=True``: COIL-Forward; ``False``: Forward-Curiosity."""

    def __init__(self, dims, action_dim: int, buffer: ReplayBuffer, net: NetConfig, config: RewardConfig, counterfactual: bool, rng):
        super().__init__(config)
        n, d, da = dims
        self.model = ForwardModel(make_encoder("set", dims, action_dim, net), action_dim, d, net)
        self.buffer, self.counterfactual, self.rng = buffer, counterfactual, rng
        self._make_optimizer()

    def loss(self, batch):
        o_a_next = gather_object(batch.next_objects, batch.goal[:, 0])  # (B, D)
        return ((self.model(batch.obs, batch.action) - o_a_next) ** 2).sum(-1).mean()

    def raw(self, batch):
        o_a_next = gather_object(batch.next_objects, batch.goal[:, 0])  # (B, D)
        if not self.counterfactual:
            return prediction_error(o_a_next, self.model(batch.obs, batch.action))
        k = self.config.counterfactuals
        pred_cf = counterfactual_outputs(self.model, self.buffer, batch.obs, batch.action, k, self.rng, batch.next_objects)  # (B, K, D)
        return coil_forward_reward(o_a_next, pred_cf)


class SuccessorReward(RewardModule):
    """Entity-centric successor features of A, learned by TD under the current policy, and a
    reward from them: ``counterfactual=True``: COIL-SF (eq. 5) on Psi_A(s, a);
    ``False``: SID on state features Psi_A(s), ||Psi(s') - Psi(s)||^2."""

    def __init__(self, dims, action_dim: int, buffer: ReplayBuffer, policy: Callable[[Obs], torch.Tensor], net: NetConfig, config: RewardConfig, counterfactual: bool, rng):
        super().__init__(config)
        n, d, da = dims
        a = action_dim if counterfactual else 0
        self.psi = SuccessorFeatures(make_encoder("set", dims, a, net), a, d, net)
        self.psi_target = copy.deepcopy(self.psi).requires_grad_(False)
        self.buffer, self.policy, self.counterfactual, self.rng = buffer, policy, counterfactual, rng
        self._make_optimizer()

    def _action(self, batch_action: torch.Tensor) -> torch.Tensor:
        return batch_action if self.counterfactual else batch_action[:, :0]  # SID's features read no action

    def loss(self, batch):
        phi = gather_object(batch.objects, batch.goal[:, 0])  # (B, D): the cumulant phi(o_A) = o_A
        with torch.no_grad():
            next_obs = batch.next_obs
            a_next = self._action(self.policy(next_obs))  # a' ~ pi(. | s', g)
            target = sf_td_target(phi, self.psi_target(next_obs, a_next), batch.done, self.config.sf_gamma)
        return ((self.psi(batch.obs, self._action(batch.action)) - target) ** 2).sum(-1).mean()

    def update(self, batch):
        metrics = super().update(batch)
        polyak_update(list(self.psi.parameters()), list(self.psi_target.parameters()), self.config.tau)
        return metrics

    def raw(self, batch):
        if self.counterfactual:
            k = self.config.counterfactuals
            psi_cf = counterfactual_outputs(self.psi, self.buffer, batch.obs, batch.action, k, self.rng, batch.next_objects)  # (B, K, d)
            return coil_sf_reward(self.psi(batch.obs, batch.action), psi_cf)
        action = self._action(batch.action)
        return prediction_error(self.psi(batch.next_obs, action), self.psi(batch.obs, action))


class Oracle(RewardModule):
    """The simulator oracle: the exact counterfactual reward, computed when the transition was
    collected (see :func:`oracle_reward`) and stored with it. An upper bound for the learned ones.

    The stored ``extras["oracle"]`` is either a (B, N, N) table with every goal's reward
    (:func:`oracle_table`, what training stores, so relabelled goals are paid exactly) or a (B,)
    reward for each transition's own goal (:func:`coil.analysis.pilot_play`'s)."""

    def raw(self, batch):
        if "oracle" not in batch.extras:
            raise ValueError("the oracle's reward is stored with each transition, and this batch has none (coil analyze: pass --oracle K)")
        r = batch.extras["oracle"]
        if r.dim() == 1:
            return r
        rows = torch.arange(len(r), device=r.device)
        return r[rows, batch.goal[:, 0], batch.goal[:, 1]]


class RND(RewardModule):
    """Random network distillation on o_A': a fixed random network and a predictor of it."""

    def __init__(self, object_dim: int, net: NetConfig, config: RewardConfig):
        super().__init__(config)
        self.target = mlp(object_dim, net.hidden, net.hidden, net.mlp_layers).requires_grad_(False)
        self.predictor = mlp(object_dim, net.hidden, net.hidden, net.mlp_layers)
        self._make_optimizer()

    def _errors(self, batch):
        o_a_next = gather_object(batch.next_objects, batch.goal[:, 0])  # (B, D)
        return prediction_error(self.target(o_a_next), self.predictor(o_a_next))

    def loss(self, batch):
        return self._errors(batch).mean()

    def raw(self, batch):
        return self._errors(batch)


def make_reward(method: str, dims, action_dim: int, buffer: ReplayBuffer, policy, net: NetConfig, config: RewardConfig, seed: int = 0) -> RewardModule:
    """The reward module of ``method`` (one of ``METHODS``) for observations of (N, D, Da) = dims."""
    rng = np.random.default_rng(seed + 1)
    if method in ("sparse-gt", "extrinsic"):
        # Sparse-GT is the paper's name for the env reward on coil's envs; it is not normalised
        return Extrinsic(dataclasses.replace(config, normalize=False))
    if method in ("coil-forward", "forward-curiosity"):
        return ForwardReward(dims, action_dim, buffer, net, config, counterfactual=method == "coil-forward", rng=rng)
    if method in ("coil-sf", "sid"):
        return SuccessorReward(dims, action_dim, buffer, policy, net, config, counterfactual=method == "coil-sf", rng=rng)
    if method == "rnd":
        return RND(dims[1], net, config)
    if method == "oracle":
        return Oracle(config)
    raise ValueError(f"method must be one of {list(METHODS)}, got {method!r}")
