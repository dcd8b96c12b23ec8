"""Goal-conditioned Soft Actor-Critic (Haarnoja et al. 2018), the RL algorithm under COIL (AAAI-24,
"Implementation Details": "for RL algorithm, we use SAC").

Twin critics with Polyak-averaged targets, combined by their mean rather than their minimum
(``twin_mean`` says why), automatic entropy tuning (target entropy -|A|). The twin critics share
one set-attention encoder that reads the action in the agent's token (``coil.nets.TwinCritic``
says why); the actor has an encoder of its own. The reward it optimises is not SAC's business:
``update`` takes a function of the sampled batch (the env's reward, or an intrinsic reward
computed at update time).
"""

from __future__ import annotations

import copy
import math
from typing import Callable

import numpy as np
import torch
from gymnasium import spaces

from coil.buffer import Batch, Obs, factored
from coil.config import NetConfig, SACConfig
from coil.nets import Actor, TwinCritic, adam, make_encoder, polyak_update

RewardFn = Callable[[Batch], torch.Tensor]


def observation_dims(observation_space) -> tuple[str, tuple[int, int, int]]:
    """The encoder kind and (N, D, Da) for an env's observation space."""
    if isinstance(observation_space, spaces.Dict):
        n, d = observation_space["objects"].shape
        return "set", (n, d, observation_space["agent"].shape[0])
    if isinstance(observation_space, spaces.Box):
        return "mlp", (1, int(np.prod(observation_space.shape)), 0)
    raise ValueError(f"coil's SAC takes coil Dict observations or a Box, got {observation_space}")


def holding_column(env) -> int | None:
    """The column of a coil env's agent observation that is 1 while it holds an object (None for
    other envs): what ``SAC``'s heads split on (``NetConfig.holding_heads``)."""
    columns = tuple(getattr(env.unwrapped, "agent_observation_columns", ()))
    return columns.index("holding") if "holding" in columns else None


def twin_mean(q1: torch.Tensor, q2: torch.Tensor) -> torch.Tensor:
    """How the twin critics' estimates combine, in the critics' target and in the actor's loss:
    their mean. Clipped double Q (Fujimoto et al. 2018; the SAC of Haarnoja et al.) takes the
    smaller one, against overestimation; it sits below the mean by half the heads' disagreement
    (in the terms of Moskovitz et al. 2021, "Tactical Optimism and Pessimism", the mean is their
    beta = 0, the minimum beta = -1). On Stacking Box the heads disagree most at the edge of A's
    reach, where "step in and grab" must win over "keep off", and the minimum's pessimism cost
    the grab: the mean lifted the simulator oracle and COIL-Forward on the full task
    (docs/results.md, "Why the mean")."""
    return 0.5 * (q1 + q2)


@torch.no_grad()
def soft_target(ac: "SAC", batch: Batch, reward: torch.Tensor) -> torch.Tensor:
    """The critics' soft target (Haarnoja et al. 2018, eq. 5, with twin critics):
    r + gamma (1 - d) (mean Q_targ(s', a') - alpha log pi(a'|s')), a' ~ pi(. | s'). (B,)"""
    a_next, logp_next = ac.actor(batch.next_obs, generator=ac.generator)  # (B, A), (B,)
    q1_t, q2_t = ac.critic_target(batch.next_obs, a_next)  # (B,) each
    return reward + ac.config.gamma * (1.0 - batch.done) * (twin_mean(q1_t, q2_t) - ac.alpha * logp_next)


def compute_loss_q(ac: "SAC", batch: Batch, reward: torch.Tensor):
    """Soft Bellman error of both critics against :func:`soft_target`. Returns the loss and
    diagnostics."""
    target = soft_target(ac, batch, reward)
    q1, q2 = ac.critic(batch.obs, batch.action)
    loss = (0.5 * (q1 - target) ** 2 + 0.5 * (q2 - target) ** 2).mean()
    return loss, {"q1": q1.detach().mean(), "q_target": target.mean()}


def compute_loss_pi(ac: "SAC", obs: Obs):
    """E[alpha log pi(a|s) - mean Q(s, a)], a ~ pi (reparameterised; eq. 7). Returns the loss and
    log pi of the sampled actions."""
    action, logp = ac.actor(obs, generator=ac.generator)
    q1, q2 = ac.critic(obs, action)
    return (ac.alpha * logp - twin_mean(q1, q2)).mean(), logp.detach()


def compute_loss_alpha(log_alpha: torch.Tensor, logp: torch.Tensor, target_entropy: float) -> torch.Tensor:
    """Temperature loss: alpha rises while the policy's entropy is below the target."""
    return -(log_alpha * (logp + target_entropy)).mean()


class SAC:
    """The agent: networks, optimisers and the update. ``act`` takes env observations."""

    @classmethod
    def for_env(cls, env, config: SACConfig = SACConfig(), net: NetConfig = NetConfig(), seed: int = 0) -> SAC:
        """The agent for ``env``'s spaces, its heads split on the env's holding column where it has
        one (:func:`holding_column`): how coil builds its agents."""
        return cls(env.observation_space, env.action_space, config, net, seed=seed, holding_column=holding_column(env))

    def __init__(self, observation_space, action_space: spaces.Box, config: SACConfig = SACConfig(), net: NetConfig = NetConfig(), seed: int = 0, holding_column: int | None = None):
        if not isinstance(action_space, spaces.Box) or len(action_space.shape) != 1:
            raise ValueError(f"SAC needs a 1-D Box action space, got {action_space}")
        self.config, self.net_config = config, net
        self.device = torch.device(config.device)
        if self.device.type == "cuda" and not torch.cuda.is_available():
            raise ValueError("SACConfig.device is 'cuda' but torch sees no CUDA device")
        torch.manual_seed(seed)
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(seed)
        self.kind, self.dims = observation_dims(observation_space)
        self.action_dim = a = action_space.shape[0]
        low, high = action_space.low.astype(np.float32), action_space.high.astype(np.float32)
        self.action_scale = torch.as_tensor((high - low) / 2, device=self.device)
        self.action_bias = torch.as_tensor((high + low) / 2, device=self.device)

        split = holding_column if net.holding_heads else None  # the agent column the heads split on (``for_env``)
        self.critic = TwinCritic(make_encoder(self.kind, self.dims, a, net), a, net, split).to(self.device)  # the action in its attention
        self.actor = Actor(make_encoder(self.kind, self.dims, 0, net), a, net, split).to(self.device)  # an encoder of its own
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.log_alpha = torch.tensor(math.log(config.init_alpha), device=self.device, requires_grad=True)
        self.target_entropy = -float(a) if config.target_entropy is None else float(config.target_entropy)
        self.actor_params = list(self.actor.parameters())
        self.critic_params = list(self.critic.parameters())
        self.target_params = list(self.critic_target.parameters())
        self.actor_opt = adam(self.actor_params, config.lr_actor)
        self.critic_opt = adam(self.critic_params, config.lr_critic)
        self.alpha_opt = adam([self.log_alpha], config.lr_alpha)
        self.updates = 0

    @property
    def alpha(self) -> torch.Tensor:
        return self.log_alpha.detach().exp()

    def obs_to_tensors(self, observations: list) -> Obs:
        """Env observations (coil Dicts, or plain arrays) as one batch."""
        obs, dev = [factored(o) for o in observations], self.device
        return Obs(
            torch.as_tensor(np.stack([o["objects"] for o in obs]), dtype=torch.float32, device=dev),  # (n, N, D)
            torch.as_tensor(np.stack([o["agent"] for o in obs]), dtype=torch.float32, device=dev),  # (n, Da)
            torch.as_tensor(np.stack([np.asarray(o["goal"], dtype=np.int64) for o in obs]), device=dev),  # (n, 2)
        )

    def act_batch(self, observations: list, deterministic: bool = False) -> np.ndarray:
        """Actions for a list of env observations (one forward pass for all), in the env's action
        units: (n, A)."""
        return self.policy(self.obs_to_tensors(observations), deterministic).cpu().numpy()

    def act(self, obs, deterministic: bool = False) -> np.ndarray:
        """An action for one env observation, in the env's action units."""
        return self.act_batch([obs], deterministic)[0]

    @torch.no_grad()
    def policy(self, obs: Obs, deterministic: bool = False) -> torch.Tensor:
        """Actions a ~ pi(. | s, g) (with ``deterministic``, the mean action) for a batch of
        observations, in env units: what the env is given, and the successor features' TD targets."""
        action, _ = self.actor(obs, deterministic=deterministic, generator=self.generator)
        return action * self.action_scale + self.action_bias

    def to_unit_action(self, env_action: torch.Tensor) -> torch.Tensor:
        """Env units to the policy's [-1, 1] (for actions stored in the buffer)."""
        return (env_action - self.action_bias) / self.action_scale

    def update(self, batch: Batch, reward_fn: RewardFn | None = None) -> dict[str, torch.Tensor]:
        """One gradient step of critics, actor and temperature on ``batch``.

        ``reward_fn(batch)`` gives the (B,) reward to optimise; by default the env's ``batch.reward``.
        Batch actions are in env units; the networks see them rescaled to [-1, 1].
        """
        reward = batch.reward if reward_fn is None else reward_fn(batch)  # (B,): rewards read env units, as their models learn them
        batch = batch._replace(action=self.to_unit_action(batch.action))  # from here on, the networks' units
        alpha = self.alpha

        loss_q, info = compute_loss_q(self, batch, reward)
        self.critic_opt.zero_grad(set_to_none=True)
        loss_q.backward()
        self.critic_opt.step()

        loss_pi, logp = compute_loss_pi(self, batch.obs)
        self.actor_opt.zero_grad(set_to_none=True)
        loss_pi.backward(inputs=self.actor_params)  # no gradients for the critics' weights
        self.actor_opt.step()

        loss_alpha = compute_loss_alpha(self.log_alpha, logp, self.target_entropy)
        self.alpha_opt.zero_grad(set_to_none=True)
        loss_alpha.backward()
        self.alpha_opt.step()

        polyak_update(self.critic_params, self.target_params, self.config.tau)
        self.updates += 1
        return {"loss_q": loss_q.detach(), "loss_pi": loss_pi.detach(), "alpha": alpha, "entropy": -logp.mean(), "reward": reward.detach().mean(), **info}

    def state_dict(self) -> dict:
        """Networks, optimisers, temperature and the update counter (for checkpoints)."""
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "log_alpha": self.log_alpha.detach().clone(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "alpha_opt": self.alpha_opt.state_dict(),
            "updates": self.updates,
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, state: dict) -> None:
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.critic_target.load_state_dict(state["critic_target"])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.alpha_opt.load_state_dict(state["alpha_opt"])
        self.updates = int(state["updates"])
        self.generator.set_state(state["generator"])
