"""Probe of the critic in the grab diagnostic (issue 30, hypothesis (b)): the action in the
critic's attention, patched into ``coil.trainer`` for this process only, then
``grab_diagnostic.py`` as usual.

coil's critic reads the action only in its heads, after the attention: Q(s, a) =
MLP(encoder(s), a), so that one encoding of s serves every action and the actor (which reads it
detached). Whether an action steps into A's reach is a relation between the action and A's
offset from the cursor, and the heads must read it from a 128-number summary of the state; at the
park points the critic's Q barely depends on the action (``park_probe.py``) although one or two
steps toward A end most parks in the simulator. Before 2026-12-13 (414f59f, a change for speed
that was not measured for learning) the action joined the agent's token, so the attention
could relate it to every object. This probe puts it back there, Q(s, a) = MLP(encoder(s, a), a),
for both heads (still one encoder), and, since that encoding depends on the action, gives the
actor an encoder of its own (state only), trained by the actor's loss. Everything else is coil's
SAC: the twin critics' mean, entropy tuning, learning rates, tau, batch and update ratio.

Usage (the record goes to ``experiments/results/grab_diagnostic/action-token/``, or ``--tag``'s)::

    python experiments/action_token_probe.py --env v1 --seeds 0 1 --steps 60000
"""

from __future__ import annotations

import copy
import sys

import torch

import coil.trainer
from coil.nets import Actor, TwinCritic, adam, make_encoder, polyak_update
from coil.sac import SAC, compute_loss_alpha, twin_mean
import grab_diagnostic


class ActionTokenCritic(TwinCritic):
    """Both heads on an encoder whose agent token holds the action too."""

    def forward(self, obs, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.heads(self.encoder(obs, action), action)


class ActionTokenSAC(SAC):
    """coil's SAC with the action in the critic's attention and an actor with its own encoder."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        net, a = self.net_config, self.action_dim
        self.critic = ActionTokenCritic(make_encoder(self.kind, self.dims, a, net), a, net).to(self.device)
        self.actor_encoder = make_encoder(self.kind, self.dims, 0, net).to(self.device)
        self.actor = Actor(self.actor_encoder.out_dim, a, net).to(self.device)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_params = list(self.actor_encoder.parameters()) + list(self.actor.parameters())
        self.critic_params = list(self.critic.parameters())
        self.target_params = list(self.critic_target.parameters())
        self.actor_opt = adam(self.actor_params, self.config.lr_actor)
        self.critic_opt = adam(self.critic_params, self.config.lr_critic)

    def sample_action(self, obs, deterministic: bool = False):
        return self.actor(self.actor_encoder(obs), deterministic=deterministic, generator=self.generator)

    @torch.no_grad()
    def policy(self, obs, deterministic: bool = False) -> torch.Tensor:
        return self.sample_action(obs, deterministic)[0] * self.action_scale + self.action_bias

    def update(self, batch, reward_fn=None) -> dict[str, torch.Tensor]:
        reward = batch.reward if reward_fn is None else reward_fn(batch)  # (B,)
        batch = batch._replace(action=self.to_unit_action(batch.action))
        alpha, gamma = self.alpha, self.config.gamma
        with torch.no_grad():
            a_next, logp_next = self.sample_action(batch.next_obs)
            target = reward + gamma * (1.0 - batch.done) * (twin_mean(*self.critic_target(batch.next_obs, a_next)) - alpha * logp_next)
        q1, q2 = self.critic(batch.obs, batch.action)
        loss_q = (0.5 * (q1 - target) ** 2 + 0.5 * (q2 - target) ** 2).mean()
        self.critic_opt.zero_grad(set_to_none=True)
        loss_q.backward()
        self.critic_opt.step()

        action, logp = self.sample_action(batch.obs)
        loss_pi = (alpha * logp - twin_mean(*self.critic(batch.obs, action))).mean()
        self.actor_opt.zero_grad(set_to_none=True)
        loss_pi.backward(inputs=self.actor_params)  # no gradients for the critics' weights
        self.actor_opt.step()

        loss_alpha = compute_loss_alpha(self.log_alpha, logp.detach(), self.target_entropy)
        self.alpha_opt.zero_grad(set_to_none=True)
        loss_alpha.backward()
        self.alpha_opt.step()

        polyak_update(self.critic_params, self.target_params, self.config.tau)
        self.updates += 1
        return {"loss_q": loss_q.detach(), "loss_pi": loss_pi.detach(), "alpha": alpha, "entropy": -logp.detach().mean(), "reward": reward.detach().mean(), "q1": q1.detach().mean(), "q_target": target.mean()}

    def state_dict(self) -> dict:
        return {**super().state_dict(), "actor_encoder": self.actor_encoder.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.actor_encoder.load_state_dict(state["actor_encoder"])


def main() -> None:
    coil.trainer.SAC = ActionTokenSAC  # what the trainer builds, and load_agent loads
    if "--tag" not in sys.argv:
        sys.argv += ["--tag", "action-token"]
    grab_diagnostic.main()


if __name__ == "__main__":
    main()
