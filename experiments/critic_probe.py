"""Probes of the critic in the grab diagnostic (issue 30, hypotheses (b) and (d)): a changed
critic, patched into ``coil.sac`` for this process only, then ``grab_diagnostic.py`` as usual.

The diagnostic's baseline found the two critic heads disagreeing on the best direction by 27-41
degrees (a `/tmp` probe on its checkpoints): the critics' aim is noise more than bias. These
probes change how noisy a critic head is:

- ``layernorm``: a LayerNorm after every hidden layer of both critic heads (as RLPD, Ball et al.
  2023, whose critics keep stable at high update ratios with it).
- ``crossq``: CrossQ's critics (Bhatt et al. 2024): a BatchNorm after every hidden layer of both
  heads, no target network, (s, a) and (s', a') normalised together in one pass; the other
  settings stay coil's (CrossQ's own also widen the critics and change Adam's momentum).
- ``goal-kv`` was the third (A and B with key and value maps of their own, the paper's rule); it
  became coil's encoder on 2026-12-21 (docs/results.md, "A's and B's own key and value maps").

Usage (the record goes to ``experiments/results/grab_diagnostic/PROBE/``, or ``--tag``'s); with
``train`` or ``eval``, that ``coil`` command with the probe's networks (a run trained so must be
evaluated and resumed so too); with ``run SCRIPT``, another diagnostic on such runs::

    python experiments/critic_probe.py layernorm --env v1 --seeds 0 1
    python experiments/critic_probe.py layernorm train coil/StackingBox-v1 --method coil-forward --seed 0 --out DIR
    python experiments/critic_probe.py layernorm eval DIR --episodes 200 --first-seed 50000
    python experiments/critic_probe.py layernorm run experiments/sinks.py DIR
"""

from __future__ import annotations

import runpy
import sys

import torch
from torch import nn

import coil.cli
import coil.nets
import coil.sac
import grab_diagnostic


def normed(head: nn.Sequential, norm) -> nn.Sequential:
    """``head`` (a ``coil.nets.mlp``) with ``norm(width)`` after each hidden Linear, before its ReLU."""
    mods = []
    for module in head:
        mods.append(module)
        if isinstance(module, nn.Linear) and module is not head[-1]:
            mods.append(norm(module.out_features))
    return nn.Sequential(*mods)


def normed_critic(norm) -> type:
    """coil's twin critic with ``norm`` in both heads. Its weights start as the baseline's under the
    same seed: the heads are built as coil builds them, and the norms draw no random numbers."""

    class NormedCritic(coil.nets.TwinCritic):
        def __init__(self, encoder: nn.Module, action_dim: int, config):
            super().__init__(encoder, action_dim, config)
            self.q1, self.q2 = normed(self.q1, norm), normed(self.q2, norm)

    return NormedCritic


def crossq_loss_q(ac, batch, reward: torch.Tensor):
    """CrossQ (Bhatt et al. 2024): no target network; (s, a) and (s', a') go through the critics in
    one batch, so that their normalisation sees both, and the target is that pass's Q(s', a')."""
    alpha, gamma, n = ac.alpha, ac.config.gamma, batch.action.shape[0]
    with torch.no_grad():
        a_next, logp_next = ac.actor(ac.critic.encoder(batch.next_obs), generator=ac.generator)  # (B, A), (B,)
    both = type(batch.obs)(*(torch.cat([now, nxt]) for now, nxt in zip(batch.obs, batch.next_obs)))
    features = ac.critic.encoder(both)  # (2B, F)
    q1, q2 = ac.critic.heads(features, torch.cat([batch.action, a_next]))  # (2B,) each
    with torch.no_grad():
        target = reward + gamma * (1.0 - batch.done) * (torch.min(q1[n:], q2[n:]) - alpha * logp_next)
    loss = (0.5 * (q1[:n] - target) ** 2 + 0.5 * (q2[:n] - target) ** 2).mean()
    return loss, features[:n].detach(), {"q1": q1[:n].detach().mean(), "q_target": target.mean()}


def crossq_loss_pi(ac, features: torch.Tensor):
    """The actor's loss with the critics' running normalisation statistics (as CrossQ does)."""
    ac.critic.eval()
    try:
        return PLAIN_LOSS_PI(ac, features)
    finally:
        ac.critic.train()


PLAIN_LOSS_PI = coil.sac.compute_loss_pi
PROBES = {
    "layernorm": (normed_critic(nn.LayerNorm), {}),
    # CrossQ uses Batch Renormalization; plain BatchNorm here
    "crossq": (normed_critic(lambda width: nn.BatchNorm1d(width, momentum=0.01)), {"compute_loss_q": crossq_loss_q, "compute_loss_pi": crossq_loss_pi}),
}


def main() -> None:
    if len(sys.argv) < 2 or sys.argv[1] not in PROBES:
        raise SystemExit(f"usage: critic_probe.py PROBE [grab_diagnostic options]; PROBE one of {sorted(PROBES)}")
    probe = sys.argv.pop(1)
    critic, losses = PROBES[probe]
    coil.sac.TwinCritic = critic  # what SAC builds its critic from
    for name, loss in losses.items():
        setattr(coil.sac, name, loss)  # what SAC.update calls
    if sys.argv[1:2] in (["train"], ["eval"]):
        raise SystemExit(coil.cli.main(sys.argv[1:]))
    if sys.argv[1:2] == ["run"]:
        sys.argv = sys.argv[2:]
        runpy.run_path(sys.argv[0], run_name="__main__")
        return
    if "--tag" not in sys.argv:
        sys.argv += ["--tag", probe]
    grab_diagnostic.main()


if __name__ == "__main__":
    main()
