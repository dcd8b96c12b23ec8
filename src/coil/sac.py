"""Goal-conditioned Soft Actor-Critic (Haarnoja et al. 2018), the RL algorithm under COIL (AAAI-24,
"Implementation Details": "for RL algorithm, we use SAC").

Twin critics with Polyak-averaged targets, automatic entropy tuning (target entropy -|A|). By
default the critics' set-attention encoder is shared with the actor, which reads its output
detached, as in SAC-AE and DrQ (Yarats et al. 2021): the encoder learns from the critic loss only,
and each update encodes a state once instead of once per network. ``NetConfig.actor_encoder="own"``
gives the actor an encoder of its own, trained by the policy loss. The reward it optimises is not SAC's business:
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
from coil.nets import Actor, TwinCritic, make_encoder

RewardFn = Callable[[Batch], torch.Tensor]


def observation_dims(observation_space) -> tuple[str, tuple[int, int, int]]:
    """The encoder kind and (N, D, Da) for an env's observation space."""
    if isinstance(observation_space, spaces.Dict):
        n, d = observation_space["objects"].shape
        return "set", (n, d, observation_space["agent"].shape[0])
    if isinstance(observation_space, spaces.Box):
        return "mlp", (1, int(np.prod(observation_space.shape)), 0)
    raise ValueError(f"coil's SAC takes coil Dict observations or a Box, got {observation_space}")


def colored_noise(beta: float, dims: int, steps: int, rng: np.random.Generator) -> np.ndarray:
    """(steps, dims) Gaussian noise with power spectrum 1/f^beta along time, each dimension scaled
    to zero mean and unit variance over the sequence: beta 0 is white noise, 1 pink, 2 red
    (Timmer and Koenig 1995: random Fourier amplitudes shaped by f^(-beta/2))."""
    if steps < 2:
        return rng.standard_normal((steps, dims))
    freqs = np.fft.rfftfreq(steps)  # (F,), 0 to 0.5 cycles per step
    freqs[0] = freqs[1]  # the mean's amplitude as the lowest frequency's, removed below anyway
    scale = freqs ** (-beta / 2.0)
    spectrum = scale * (rng.standard_normal((dims, freqs.size)) + 1j * rng.standard_normal((dims, freqs.size)))
    x = np.fft.irfft(spectrum, n=steps, axis=-1)  # (dims, steps)
    x = (x - x.mean(axis=-1, keepdims=True)) / x.std(axis=-1, keepdims=True)
    return x.T


def polyak_update(params: list[torch.Tensor], target_params: list[torch.Tensor], tau: float) -> None:
    """target <- (1 - tau) * target + tau * params, for all tensors at once."""
    with torch.no_grad():
        torch._foreach_lerp_(target_params, params, tau)


def compute_loss_q(critic, critic_target, actor, actor_encoder, batch: Batch, reward: torch.Tensor, alpha: torch.Tensor, gamma, generator=None, last: Batch | None = None, model_reward=None, weights=None, mean_target: bool = False):
    """Soft Bellman error of both critics against the clipped double-Q target.

    ``gamma`` is a float or a (B,) discount per row; the target bootstraps from ``last``'s next
    states (the last step of an n-step return; by default ``batch`` itself). With
    ``model_reward(obs, action)`` (B,) the critics hold Q minus the reward of their own action
    (``SACConfig.model_reward``): the bootstrap adds it back at the next state. ``weights`` (B,)
    weigh the rows' squared errors (prioritised replay's importance weights). With ``mean_target``
    the target bootstraps from the policy's mean action and has no entropy term
    (``SACConfig.target_action="mean"``): the critics then learn the mean policy's Q. Returns the loss,
    the (detached) state features the critic computed, and diagnostics, among them each row's
    ``td_error`` (B,), the twins' mean."""
    last = batch if last is None else last
    with torch.no_grad():
        next_obs = last.next_obs
        a_next, logp_next = actor(actor_encoder(next_obs), deterministic=mean_target, generator=generator)  # (B, A), (B,) or None
        if mean_target:
            logp_next = torch.zeros_like(reward)  # the mean policy's value: no entropy term
        q1_t, q2_t = critic_target(next_obs, a_next)  # (B,) each
        q_next = torch.min(q1_t, q2_t) if model_reward is None else torch.min(q1_t, q2_t) + model_reward(next_obs, a_next)
        target = reward + gamma * (1.0 - last.done) * (q_next - alpha * logp_next)  # (B,)
    features = critic.encoder(batch.obs)  # (B, F)
    q1, q2 = critic.heads(features, batch.action)
    squared = 0.5 * (q1 - target) ** 2 + 0.5 * (q2 - target) ** 2  # (B,)
    loss = squared.mean() if weights is None else (weights * squared).mean()
    td_error = 0.5 * ((q1 - target).abs() + (q2 - target).abs()).detach()
    return loss, features.detach(), {"q1": q1.detach().mean(), "q_target": target.mean(), "td_error": td_error}


def n_step_return(rewards: torch.Tensor, valid: torch.Tensor, gamma: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """From per-step rewards and validity (B, n) (valid a prefix of each row, its first step always
    valid): the discounted sum over the valid steps (B,), the discount gamma^m of the bootstrap
    after them (B,), and m - 1, the index of each row's last valid step (B,) int64."""
    steps = valid.shape[1]
    powers = gamma ** torch.arange(steps, dtype=rewards.dtype, device=rewards.device)  # (n,)
    mask = valid.to(rewards.dtype)
    m = valid.sum(dim=1)  # (B,)
    return (rewards * mask * powers).sum(dim=1), gamma ** m.to(rewards.dtype), m - 1


def compute_loss_pi(actor, critic, actor_features: torch.Tensor, critic_features: torch.Tensor, alpha: torch.Tensor, generator=None, model_reward=None, mean_q_weight: float = 0.0):
    """E[alpha * log pi(a|s) - min Q(s, a)], a ~ pi (reparameterised); the critics' state features
    come detached, the actor's are the same (shared encoder) or its own encoder's. With
    ``model_reward(action)`` (B,), Q is the critics' plus the reward's model at the action,
    differentiated through that model. ``mean_q_weight`` w adds -w * min Q(s, tanh(mu)), a
    deterministic policy gradient (Silver et al. 2014) on the policy's mean action."""

    def q_of(action):
        q1, q2 = critic.heads(critic_features, action)
        return torch.min(q1, q2) if model_reward is None else torch.min(q1, q2) + model_reward(action)

    action, logp = actor(actor_features, generator=generator)
    loss = (alpha * logp - q_of(action)).mean()
    if mean_q_weight > 0.0:
        mean_action, _ = actor(actor_features, deterministic=True)
        loss = loss - mean_q_weight * q_of(mean_action).mean()
    return loss, logp.detach()


def compute_loss_alpha(log_alpha: torch.Tensor, logp: torch.Tensor, target_entropy: float) -> torch.Tensor:
    """Temperature loss: alpha rises while the policy's entropy is below the target."""
    return -(log_alpha * (logp + target_entropy)).mean()


def _adam(params, lr: float) -> torch.optim.Adam:
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError):  # fused kernels missing for this device or build
        return torch.optim.Adam(params, lr=lr)


class SAC:
    """The agent: networks, optimisers and the update. ``act`` takes env observations."""

    def __init__(self, observation_space, action_space: spaces.Box, config: SACConfig = SACConfig(), net: NetConfig = NetConfig(), seed: int = 0):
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

        def encoder(extra_dim: int = 0):
            return make_encoder(self.kind, self.dims, extra_dim, net)

        self.critic = TwinCritic(encoder(), a, net).to(self.device)
        self.actor = Actor(self.critic.encoder.out_dim, a, net).to(self.device)
        if net.actor_encoder == "own":
            self.actor.encoder = encoder().to(self.device)  # a submodule: in actor_params and the checkpoint
        self.actor_encoder = self.actor.encoder if net.actor_encoder == "own" else self.critic.encoder  # what the actor reads
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.log_alpha = torch.tensor(math.log(config.init_alpha), device=self.device, requires_grad=True)
        self.target_entropy = -float(a) if config.target_entropy is None else float(config.target_entropy)
        self.actor_params = list(self.actor.parameters())
        self.critic_params = list(self.critic.parameters())
        self.target_params = list(self.critic_target.parameters())
        self.actor_opt = _adam(self.actor_params, config.lr_actor)
        self.critic_opt = _adam(self.critic_params, config.lr_critic)
        self.alpha_opt = _adam([self.log_alpha], config.lr_alpha)
        self.updates = 0

    @property
    def alpha(self) -> torch.Tensor:
        return self.log_alpha.detach().exp()

    def obs_to_tensors(self, obs) -> Obs:
        """One env observation (a coil Dict, or a plain array) as a batch of one."""
        obs, dev = factored(obs), self.device
        return Obs(
            torch.as_tensor(obs["objects"], dtype=torch.float32, device=dev).unsqueeze(0),
            torch.as_tensor(obs["agent"], dtype=torch.float32, device=dev).unsqueeze(0),
            torch.as_tensor(np.asarray(obs["goal"], dtype=np.int64), device=dev).unsqueeze(0),
        )

    @torch.no_grad()
    def act(self, obs, deterministic: bool = False, noise: np.ndarray | None = None) -> np.ndarray:
        """An action for one env observation, in the env's action units. ``noise`` (A,) is the
        standard normal draw to use (one step of :func:`colored_noise`), else a fresh one."""
        features = self.actor_encoder(self.obs_to_tensors(obs))
        eps = None if noise is None else torch.as_tensor(noise, dtype=torch.float32, device=self.device).reshape(1, -1)
        action, _ = self.actor(features, deterministic=deterministic, generator=self.generator, eps=eps)
        return (action[0] * self.action_scale + self.action_bias).cpu().numpy()

    @torch.no_grad()
    def policy(self, obs: Obs) -> torch.Tensor:
        """Actions a ~ pi(. | s, g) for a batch of observations, in env units (for the successor
        features' TD targets)."""
        action, _ = self.actor(self.actor_encoder(obs), generator=self.generator)
        return action * self.action_scale + self.action_bias

    def to_unit_action(self, env_action: torch.Tensor) -> torch.Tensor:
        """Env units to the policy's [-1, 1] (for actions stored in the buffer)."""
        return (env_action - self.action_bias) / self.action_scale

    def update(self, batch: Batch, reward_fn: RewardFn | None = None, valid: torch.Tensor | None = None, weights: torch.Tensor | None = None) -> dict[str, float]:
        """One gradient step of critics, actor and temperature on ``batch``.

        ``reward_fn(batch)`` gives the (B,) reward to optimise; by default the env's ``batch.reward``.
        Batch actions are in env units; the networks see them rescaled to [-1, 1]. With ``valid``
        (B, n), ``batch`` holds n consecutive steps of B sequences (step-major, as
        :meth:`ReplayBuffer.sample_sequences` gives) and the critics learn n-step returns over each
        sequence's valid steps (rewards of the later steps without their entropy terms).
        ``weights`` (B,) weigh the critics' loss per row (prioritised replay); the returned
        ``td_error`` (B,) gives the rows' new priorities.
        """
        gamma, last, model_reward = self.config.gamma, None, None
        if self.config.model_reward:
            if not getattr(reward_fn, "of_state_action", False):
                raise ValueError("SACConfig.model_reward needs a reward that is a function of (s, a): coil-sf, or coil-forward with forward_target 'predicted'")

            def model_reward(obs, unit_action):  # the normalised reward of the policy's actions
                env_action = unit_action * self.action_scale + self.action_bias
                return reward_fn.scaled(reward_fn.raw_state_action(obs, env_action))

        if valid is None:
            reward = batch.reward if reward_fn is None else reward_fn(batch)
            step_reward = reward
        else:
            b, n = valid.shape
            rewards = (batch.reward if reward_fn is None else reward_fn(batch)).view(n, b).T  # (B, n)
            step_reward = rewards[:, 0]
            reward, gamma, last_step = n_step_return(rewards, valid, gamma)
            last = batch.rows(last_step * b + torch.arange(b, device=last_step.device))
            batch = batch.rows(slice(0, b))
        batch = batch._replace(action=self.to_unit_action(batch.action))
        alpha = self.alpha

        loss_q, features, info = compute_loss_q(
            self.critic,
            self.critic_target,
            self.actor,
            self.actor_encoder,
            batch,
            reward if model_reward is None else torch.zeros_like(reward),  # the critics hold Q - r
            alpha,
            gamma,
            self.generator,
            last,
            model_reward,
            weights,
            self.config.target_action == "mean",
        )
        self.critic_opt.zero_grad(set_to_none=True)
        loss_q.backward()
        self.critic_opt.step()

        actor_features = features if self.actor_encoder is self.critic.encoder else self.actor_encoder(batch.obs)
        reward_of_action = None if model_reward is None else (lambda action: model_reward(batch.obs, action))
        loss_pi, logp = compute_loss_pi(
            self.actor, self.critic, actor_features, features, alpha, self.generator, reward_of_action, self.config.mean_q_weight
        )
        self.actor_opt.zero_grad(set_to_none=True)
        loss_pi.backward(inputs=self.actor_params)  # no gradients for the critics' weights
        self.actor_opt.step()

        loss_alpha = compute_loss_alpha(self.log_alpha, logp, self.target_entropy)
        self.alpha_opt.zero_grad(set_to_none=True)
        loss_alpha.backward()
        self.alpha_opt.step()

        polyak_update(self.critic_params, self.target_params, self.config.tau)
        self.updates += 1
        return {
            "loss_q": loss_q.detach(),
            "loss_pi": loss_pi.detach(),
            "alpha": alpha,
            "entropy": -logp.mean(),
            "reward": step_reward.detach().mean(),
            **info,
        }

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
