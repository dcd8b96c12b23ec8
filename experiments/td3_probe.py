"""Probe of the learner in the grab diagnostic (issue 30, hypothesis (d)): TD3 (Fujimoto et al.
2018) in place of SAC, patched into ``coil.trainer`` for this process only, then
``grab_diagnostic.py`` as usual.

TD3 is SAC's deterministic sibling, known to be precise at goal reaching: a deterministic actor
tanh(mu(s)), trained every ``POLICY_DELAY`` critic steps to maximise Q1(s, mu(s)); target policy
smoothing, a' = clip(mu_targ(s') + clip(N(0, POLICY_NOISE), -NOISE_CLIP, NOISE_CLIP), -1, 1) in
the twin critics' target (which keeps a sharp peak of Q from being exploited, and smooths Q over
nearby actions only); exploration by N(0, EXPLORATION_NOISE) on the actor's action, and no entropy
term. Everything else is coil's: the same networks (the actor's log-std outputs go unused), the
critics' encoder shared with the actor as coil's SAC does, the same discount, learning rates, tau,
batch and update ratio, and the env's mean action is the deterministic policy, as before.

Usage (the record goes to ``experiments/results/grab_diagnostic/td3/``, or ``--tag``'s)::

    python experiments/td3_probe.py --env v1 --seeds 0 1
"""

from __future__ import annotations

import copy
import sys

import torch

import coil.trainer
from coil.nets import polyak_update
from coil.sac import SAC
import grab_diagnostic

EXPLORATION_NOISE, POLICY_NOISE, NOISE_CLIP, POLICY_DELAY = 0.1, 0.2, 0.5, 2  # the TD3 paper's


class TD3(SAC):
    """coil's SAC with TD3's update and exploration; ``alpha`` is 0 and never learned."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.actor_target_params = list(self.actor_target.parameters())

    @property
    def alpha(self) -> torch.Tensor:
        return torch.zeros((), device=self.device)

    def mean_action(self, actor, features: torch.Tensor) -> torch.Tensor:
        return actor(features, deterministic=True)[0]  # tanh(mu): (B, A)

    def noise(self, like: torch.Tensor, scale: float) -> torch.Tensor:
        return scale * torch.randn(like.shape, generator=self.generator, device=like.device, dtype=like.dtype)

    @torch.no_grad()
    def policy(self, obs, deterministic: bool = False) -> torch.Tensor:
        action = self.mean_action(self.actor, self.critic.encoder(obs))
        if not deterministic:
            action = (action + self.noise(action, EXPLORATION_NOISE)).clamp(-1.0, 1.0)
        return action * self.action_scale + self.action_bias

    def update(self, batch, reward_fn=None) -> dict[str, torch.Tensor]:
        reward = batch.reward if reward_fn is None else reward_fn(batch)  # (B,)
        batch = batch._replace(action=self.to_unit_action(batch.action))
        with torch.no_grad():
            a_next = self.mean_action(self.actor_target, self.critic_target.encoder(batch.next_obs))
            a_next = (a_next + self.noise(a_next, POLICY_NOISE).clamp(-NOISE_CLIP, NOISE_CLIP)).clamp(-1.0, 1.0)
            q1_t, q2_t = self.critic_target(batch.next_obs, a_next)
            target = reward + self.config.gamma * (1.0 - batch.done) * torch.min(q1_t, q2_t)  # (B,)
        features = self.critic.encoder(batch.obs)
        q1, q2 = self.critic.heads(features, batch.action)
        loss_q = (0.5 * (q1 - target) ** 2 + 0.5 * (q2 - target) ** 2).mean()
        self.critic_opt.zero_grad(set_to_none=True)
        loss_q.backward()
        self.critic_opt.step()
        info = {"loss_q": loss_q.detach(), "alpha": self.alpha, "reward": reward.detach().mean(), "q1": q1.detach().mean(), "q_target": target.mean()}

        self.updates += 1
        if self.updates % POLICY_DELAY == 0:
            features = features.detach()
            loss_pi = -self.critic.heads(features, self.mean_action(self.actor, features))[0].mean()
            self.actor_opt.zero_grad(set_to_none=True)
            loss_pi.backward(inputs=self.actor_params)
            self.actor_opt.step()
            polyak_update(self.critic_params, self.target_params, self.config.tau)
            polyak_update(self.actor_params, self.actor_target_params, self.config.tau)
            info["loss_pi"] = loss_pi.detach()
        return info

    def state_dict(self) -> dict:
        return {**super().state_dict(), "actor_target": self.actor_target.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.actor_target.load_state_dict(state["actor_target"])


def main() -> None:
    coil.trainer.SAC = TD3  # what the trainer builds, and load_agent loads
    if "--tag" not in sys.argv:
        sys.argv += ["--tag", "td3"]
    grab_diagnostic.main()


if __name__ == "__main__":
    main()
