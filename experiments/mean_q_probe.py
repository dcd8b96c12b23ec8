"""Probe of the learner in the grab diagnostic (issue 30): SAC without the twin critics' pessimism.

coil's SAC takes the smaller of its two critics twice: in the critics' target (clipped double Q,
r + gamma (min Q_targ(s', a') - alpha log pi)) and in the actor's loss (alpha log pi - min Q(s,
a)). The minimum is below the mean by half the heads' disagreement, so it costs most where the two
heads disagree most. The grab diagnostic finds them disagreeing most at the edge of A's reach (the
heads' best directions 34 degrees apart at 0.35-0.6 from A's centre, against 26-32 farther out, on
8 seeds), exactly where "step in and grab" is worth more than "keep off". If the pessimism is what
smears the edge, a learner that averages the heads instead should reach and grab more precisely.

This patches ``coil.sac``'s two loss functions for this process only, so that both use the mean of
the two heads (the target then being that of a single critic fitted twice, the overestimation that
clipped double Q guards against left in), then runs ``grab_diagnostic.py`` as usual. Usage (the
record goes to ``experiments/results/grab_diagnostic/mean-q/``, or ``--tag``'s)::

    python experiments/mean_q_probe.py --env v1 --seeds 0 1
"""

from __future__ import annotations

import sys

import torch

import coil.sac
import grab_diagnostic


def mean_q_loss(ac, batch, reward):
    """``coil.sac.compute_loss_q`` with the mean of the target heads in place of their minimum."""
    alpha, gamma = ac.alpha, ac.config.gamma
    with torch.no_grad():
        a_next, logp_next = ac.actor(ac.critic.encoder(batch.next_obs), generator=ac.generator)
        q1_t, q2_t = ac.critic_target(batch.next_obs, a_next)
        target = reward + gamma * (1.0 - batch.done) * (0.5 * (q1_t + q2_t) - alpha * logp_next)
    features = ac.critic.encoder(batch.obs)
    q1, q2 = ac.critic.heads(features, batch.action)
    loss = (0.5 * (q1 - target) ** 2 + 0.5 * (q2 - target) ** 2).mean()
    return loss, features.detach(), {"q1": q1.detach().mean(), "q_target": target.mean()}


def mean_q_actor_loss(ac, features):
    """``coil.sac.compute_loss_pi`` with the mean of the heads in place of their minimum."""
    action, logp = ac.actor(features, generator=ac.generator)
    q1, q2 = ac.critic.heads(features, action)
    return (ac.alpha * logp - 0.5 * (q1 + q2)).mean(), logp.detach()


def main() -> None:
    coil.sac.compute_loss_q, coil.sac.compute_loss_pi = mean_q_loss, mean_q_actor_loss
    if "--tag" not in sys.argv:
        sys.argv += ["--tag", "mean-q"]
    grab_diagnostic.main()


if __name__ == "__main__":
    main()
