"""Probe (issue 30): learner changes that might make a grab the reward pays little worth its discount.

``hold_probe.py`` showed that the oracle stops parking beside A when the grab is paid (0.307 ->
0.607 on the grab diagnostic at 15,000 steps, 0.818 -> 0.938 on the full task), but the exact
reward is the oracle's definition: the fix has to live in the learner. Each variant here patches
coil's SAC for the whole process, trains the oracle on the grab diagnostic (``grab_diagnostic.py``:
2 boxes side by side, 15,000 steps) and writes the diagnostic's record under
``experiments/results/grab_diagnostic/VARIANT/``, beside ``oracle-15k`` (the oracle as it is) and
``hold-pay`` (the ceiling):

- ``grab-aux``: the critics' encoder also learns to predict, from (s, a), whether A is held after
  the step (a logistic head on the critics' features, its binary cross-entropy added to the
  critics' loss with weight ``AUX_WEIGHT``; the label is A's ``held`` column in the next
  observation, as the hindsight goals read it: no reward). The critics smear the edge of A's reach
  0.2-0.5 outward; a loss that is decided exactly at that edge makes the encoder carve it, so the
  Q heads can put a step into reach apart from a step beside it. Auxiliary tasks on the shared
  representation are an old device (Jaderberg et al. 2017, "UNREAL").
- ``optimism``: the actor maximises the larger of the twin critics instead of their mean (the
  target stays the mean). In the terms of Moskovitz et al. 2021 ("Tactical Optimism and
  Pessimism") the minimum is beta = -1, the mean beta = 0, this beta = +1; going from the minimum
  to the mean lifted the oracle (0.723 -> 0.812 on the full task), and the heads disagree most at
  A's edge, so the next step along that line is a probe.
- ``edge-batches``: a quarter of every SAC batch comes from the transitions of the ``EDGE_STEPS``
  steps up to and including a grab (the cursor holding nothing before it, one episode), each with
  its hindsight goal (A the box grabbed); the rest is the usual batch, as change-rich batches
  (``--reward-change-batch 0.25``) do for the reward's model and its rare stacking steps. The rows are chosen from the
  held flags of the observations, as the hindsight goals are: no reward is read.
- ``ensemble``: ``ENSEMBLE`` Q heads on the critics' shared encoder instead of two, each regressed on
  its own against the target, combined by their mean wherever the twin critics' mean is read (the
  target and the actor's loss). At the parks the critics' action gap is 0.1-1% of Q; the mean of
  two heads instead of their minimum lifted the oracle, and an ensemble's mean averages the heads'
  noise further down (REDQ, Chen et al. 2021, ensembles
  critics for the same reason, with a minimum over a random pair as its target).
- ``wide-critic``: the critics (their encoder and heads) ``WIDE`` wide, the actor and any reward
  model as configured (``net.hidden``), to tell whether a lift of ``--set net.hidden=128`` is the
  critics' precision or the actor's.
- ``action-in-objects``: the critics' encoder gives the action to every object's token, not only
  to the agent's (the actor and the reward's models as they are). ``actor_probe.py`` found the
  critic pricing the grab's one-step consequences wrongly, though it values the states they lead
  to well: at 114 of 132 burials of A (a grabbed box dropped onto A within the step) the critic's
  V of the buried state is below that of the same step with the grab off, by a median 22-61% per
  run, and still its Q ranks the burying grab first at 90. Whether a box is grabbed and where the
  move carries it is a relation between the action and that box's offset from the cursor, and
  whether a step brings A into reach one between the action and A's offset; with the action in
  the agent's token only, the queries A and B must combine it with the other tokens through one
  attention; here each token can compute its own relation to the action.
- ``action-in-a``: as ``action-in-objects``, but the action joins A's token alone (and the
  agent's, as always). ``action-in-objects`` cut COIL-Forward's parks with A clear on all
  five seeds (60 to 16), and on one of them, as on both of the oracle's, the policy took
  to grabbing B at the start and holding it for the rest of the episode (holding B 5 to 21 on
  COIL-Forward s0, s1, s3, 4 to 26 on the oracle's). A step into A's reach relates the action to A
  alone; with the action kept out of B's token, does the gain stay and the grab of B go?
- ``self-attention``: the critics' encoder runs one self-attention block over all its tokens (A, B,
  the other objects, the agent with the action) before the goal queries. ``action-in-objects``
  fixed COIL-Forward's parks but neither method's burials, and cost the oracle: whether a grab
  drops the grabbed box on A relates the action, that box and A, three tokens, which the goal
  queries' single attention over the others cannot combine, while after one round of
  self-attention the grabbed box's token can hold the action and A's offset together.
- ``grab-sign``: the grab as the binary command it is. The env reads only the grab's sign (a
  box is held while grab > 0), so Q(s, a) has a step at grab = 0 wherever a box is in reach,
  which a smooth critic that reads the grab as one more input smears: at the burials of A its Q
  of the burying grab and of the same step with the grab off differ by about 1% (median per
  run -0.3% to +1.9%), while V of the buried state is a quarter to three fifths below V after
  the grab off. Here each critic head reads the velocities alone and gives two values, Q with
  the grab off and with it on; a stored action picks one by its sign. The actor's loss and the
  critics' target take the expectation over the grab's sign exactly: with p = P(grab > 0) =
  Phi(mu_grab / sigma_grab) of the actor's Gaussian (tanh keeps the sign), the value of a
  sampled action is p Q_on + (1 - p) Q_off, so the actor's grab is moved by Q_on - Q_off itself,
  as hybrid SAC does with a discrete action (Delalleau et al. 2019); the entropy term is SAC's
  as it is. The deterministic policy's grab, tanh(mu), has the likelier sign. Stacking Box's
  grab is the last action column.
- ``prioritized``: the SAC batch drawn with probability proportional to priority ** ``PER_ALPHA``,
  a row's priority its last |TD error| (the twin mean's, plus ``PER_EPS``; a new row gets the
  largest priority so far), each row's squared error weighted by (N P(i)) ** -``PER_BETA``
  normalised by the batch's largest (prioritized replay, Schaul et al. 2016; alpha 0.6 and a fixed
  beta 0.5, as Dopamine's Rainbow has them). ``burial_fit.py`` found the first burials of A, about
  a hundred rows of 150,000, fitted 40-75% too high while random rows fit within 1%: rows of large
  TD error, which this draws more often. The reward model's batches stay uniform.
- ``plain``: no patch, for a config change alone (``--set sac.gamma=0.9``).

Every record here was made with one head per network, coil's default until 2026-12-24, so every
variant trains with ``net.holding_heads=false`` unless ``--set net.holding_heads=true`` (not for
``grab-aux`` and ``ensemble``, which replace the critics' heads). The heads split by holding, now
coil's default, were this probe's ``holding-heads`` variant; its records
(``grab_diagnostic/holding-heads``, ``learner_probe/holding-heads``) are
``plain --set net.holding_heads=true --tag holding-heads`` (the same parameters).

``--campaign`` trains a variant on a 3-object run's config of the campaign (the oracle's unless
``--method`` names another; as ``hold_probe.py --campaign`` does, 150,000 steps) into
``experiments/results/learner_probe/VARIANT/3obj-METHOD-sSEED``; ``--failures`` then prints
``failures.py --fresh`` of each finished run, and ``--burials`` runs ``actor_probe.py --burials``
on it, under the variant's patch (which its checkpoint needs).
Usage, one process per seed::

    python experiments/learner_probe.py grab-aux --seeds 0 [--steps 15000]
    python experiments/learner_probe.py grab-aux --table
    python experiments/learner_probe.py optimism --campaign --seeds 0 [--steps 150000] [--method coil-forward]
    python experiments/learner_probe.py plain --campaign --set sac.gamma=0.9 --tag gamma-0.9 --seeds 0
    python experiments/learner_probe.py plain --campaign --set net.hidden=128 --tag hidden-128 --seeds 0 --method coil-forward
    python experiments/learner_probe.py wide-critic --campaign --method coil-forward --seeds 0 1 --table --failures
    python experiments/learner_probe.py plain --set net.holding_heads=true --tag holding-heads --campaign --seeds 0
    python experiments/learner_probe.py action-in-objects --set net.holding_heads=true --campaign --method coil-forward --seeds 2
    python experiments/learner_probe.py action-in-objects --set net.holding_heads=true --campaign --method coil-forward --seeds 2 4 --table --failures --burials
    python experiments/learner_probe.py action-in-a --set net.holding_heads=true --campaign --method coil-forward --seeds 1
    python experiments/learner_probe.py self-attention --set net.holding_heads=true --campaign --seeds 0
    python experiments/learner_probe.py grab-sign --set net.holding_heads=true --seeds 0 1 2 3
    python experiments/learner_probe.py prioritized --set net.holding_heads=true --seeds 0 1 2 3
    python experiments/learner_probe.py grab-sign --set net.holding_heads=true --campaign --method coil-forward --seeds 0 1 --table --failures --burials

What each measured: docs/results.md, "Learner changes for a grab the reward pays little" and
"Every layer twice as wide", "Separate heads for holding and not holding", "The action in every
object's token", "One round of self-attention in the critics", "The grab's two values", "The critics at the first burials".
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from actor_probe import BURIALS_HEADER, burials, burials_row
from failures import report
from grab_diagnostic import OUT, diagnosed_run, run_config, table
from hold_probe import HELD, campaign_run, campaign_table

from coil import nets, sac
from coil.buffer import ReplayBuffer, held_object, relabel_goals
from coil.sweep import FRESH_EPISODES

CAMPAIGN_OUT = Path(__file__).resolve().parent / "results" / "learner_probe"
AUX_WEIGHT = 1.0
ENSEMBLE = 10
WIDE = 128
FLAT = "net.holding_heads=false"  # one head per network, coil's default until 2026-12-24
EDGE_FRACTION, EDGE_STEPS = 0.25, 5  # 5 steps: 1 world unit at full speed, where the parks lie

PLAIN_CRITIC_INIT, PLAIN_LOSS_Q, PLAIN_SAMPLE = nets.TwinCritic.__init__, sac.compute_loss_q, ReplayBuffer.sample


def flat_heads_only(variant: str, holding_column) -> None:
    if holding_column is not None:
        raise SystemExit(f"{variant} replaces the critics' heads: it runs on flat heads only (no --set net.holding_heads=true)")


def critic_init_with_aux(self, encoder, action_dim, config, holding_column=None):
    flat_heads_only("grab-aux", holding_column)
    PLAIN_CRITIC_INIT(self, encoder, action_dim, config)
    self.aux = nets.mlp(encoder.out_dim + action_dim, config.hidden, 1, config.mlp_layers)  # logit of "A held after the step"


def critic_forward_keeping_features(self, obs, action):
    x = torch.cat([self.encoder(obs, action), action], dim=-1)  # (B, F + A)
    self.features = x  # the last call's, for the auxiliary loss
    return self.q1(x).squeeze(-1), self.q2(x).squeeze(-1)


def loss_q_with_aux(ac, batch, reward):
    """The critics' soft Bellman loss plus the auxiliary one. ``compute_loss_q`` calls the critic on
    (s, a) last, so its kept features are this batch's."""
    loss, info = PLAIN_LOSS_Q(ac, batch, reward)
    rows = torch.arange(len(batch.goal), device=batch.goal.device)
    label = (batch.next_obs.objects[rows, batch.goal[:, 0], HELD] > 0.5).float()  # (B,)
    aux = F.binary_cross_entropy_with_logits(ac.critic.aux(ac.critic.features).squeeze(-1), label)
    return loss + AUX_WEIGHT * aux, {**info, "aux": aux.detach()}


def critic_init_ensemble(self, encoder, action_dim, config, holding_column=None):
    flat_heads_only("ensemble", holding_column)
    PLAIN_CRITIC_INIT(self, encoder, action_dim, config)
    self.more = torch.nn.ModuleList(nets.mlp(encoder.out_dim + action_dim, config.hidden, 1, config.mlp_layers) for _ in range(ENSEMBLE - 2))


def critic_forward_ensemble(self, obs, action):
    """Every head's Q, kept as ``self.q_all`` (K, B); returned as the means of the even and the odd
    heads, whose mean (``sac.twin_mean``) is the mean of all K."""
    x = torch.cat([self.encoder(obs, action), action], dim=-1)  # (B, F + A)
    self.q_all = torch.stack([self.q1(x), self.q2(x), *(head(x) for head in self.more)]).squeeze(-1)  # (K, B)
    return self.q_all[0::2].mean(0), self.q_all[1::2].mean(0)


def loss_q_ensemble(ac, batch, reward):
    """``sac.compute_loss_q`` with every head regressed on ``sac.soft_target`` (the target heads'
    mean), the squared errors averaged over heads and rows (for K = 2, coil's loss)."""
    target = sac.soft_target(ac, batch, reward)  # (B,)
    q1, _ = ac.critic(batch.obs, batch.action)
    loss = (ac.critic.q_all - target).pow(2).mean()
    return loss, {"q1": q1.detach().mean(), "q_target": target.mean(), "q_spread": ac.critic.q_all.detach().std(0).mean()}


def loss_pi_optimistic(ac, obs):
    """SAC's actor loss with the larger twin critic in place of their mean."""
    action, logp = ac.actor(obs, generator=ac.generator)
    q1, q2 = ac.critic(obs, action)
    return (ac.alpha * logp - torch.maximum(q1, q2)).mean(), logp.detach()


def edge_rows(buffer: ReplayBuffer) -> np.ndarray:
    """The stored rows at most ``EDGE_STEPS - 1`` steps before a grab, the grab's included, in which the
    cursor holds nothing and which lie in the grab's episode (the buffer must not have wrapped)."""
    n = buffer.size
    held_now = held_object(buffer.objects[:n], buffer.held_column)
    held_next = held_object(buffer.next_objects[:n], buffer.held_column)
    follows = buffer._follows(np.arange(n - 1), np.arange(1, n))  # row i + 1 is the step after row i
    grabs = np.flatnonzero((held_now < 0) & (held_next >= 0))
    rows, alive = [grabs], np.ones(len(grabs), dtype=bool)
    for k in range(1, EDGE_STEPS):
        row = grabs - k
        alive &= row >= 0
        alive[alive] &= follows[row[alive]] & (held_now[row[alive]] < 0)
        rows.append(row[alive])
    return np.concatenate(rows)


def sample_with_edges(self, batch_size, rng, relabel=0.0, changes=0.0):
    """The agent's batches (no change-rich rows: those are the reward model's) with their last
    ``EDGE_FRACTION`` from :func:`edge_rows`, relabelled with their hindsight goals."""
    if changes > 0 or self.held_column is None or self.capacity <= self.size:
        return PLAIN_SAMPLE(self, batch_size, rng, relabel, changes)
    idx = self._starts(batch_size, rng)
    goal = self._goals(idx, rng, relabel)
    pool, _ = self._cached("edge_rows", lambda: edge_rows(self))
    m = int(round(EDGE_FRACTION * batch_size))
    if len(pool) and m:
        pick = pool[rng.integers(0, len(pool), size=m)]
        idx[-m:] = pick
        goal[-m:] = relabel_goals(self.goal[pick].astype(np.int64), 1.0, self.objects.shape[1], rng, self.hindsight(pick))
    return self._batch(idx, goal)


def make_encoder_wide_with_action(kind, dims, extra_dim, config):
    """``nets.make_encoder``, ``WIDE`` wide for the encoder that reads the action (the critics')."""
    return nets.make_encoder(kind, dims, extra_dim, dataclasses.replace(config, hidden=WIDE) if extra_dim else config)


def wide_twin_critic(encoder, action_dim, config, holding_column=None):
    return nets.TwinCritic(encoder, action_dim, dataclasses.replace(config, hidden=WIDE), holding_column)


class ActionInObjectsEncoder(nets.SetEncoder):
    """``nets.SetEncoder`` whose extra input (the action) joins every object's token as well as the
    agent's, for the critics: see ``action-in-objects``."""

    def __init__(self, object_dim, agent_dim, extra_dim, config):
        super().__init__(object_dim + extra_dim, agent_dim, extra_dim, config)

    def object_action(self, obs, extra):
        """The action each object's row gets (B, N, A): the same in every row."""
        return extra[:, None].expand(-1, obs.objects.shape[1], -1)

    def forward(self, obs, extra=None):
        objects = torch.cat([obs.objects, self.object_action(obs, extra)], dim=-1)  # (B, N, D + A)
        return super().forward(type(obs)(objects, obs.agent, obs.goal), extra)


class ActionInAEncoder(ActionInObjectsEncoder):
    """``ActionInObjectsEncoder`` with the action in A's token alone (zeros in the others' rows),
    for the critics: see ``action-in-a``."""

    def object_action(self, obs, extra):
        is_a = torch.nn.functional.one_hot(obs.goal[:, 0], obs.objects.shape[1]).unsqueeze(-1)  # (B, N, 1)
        return is_a * extra[:, None]


class SelfAttentionEncoder(nets.SetEncoder):
    """``nets.SetEncoder`` with one self-attention block over all its tokens before the goal
    queries, for the critics: see ``self-attention``. Every token queries every token (the others'
    and the agent's queries, keys and values under shared maps; A's and B's keys and values under
    maps of their own, as in the goal queries), so the output stays invariant to the order of the
    other objects."""

    def __init__(self, object_dim, agent_dim, extra_dim, config):
        super().__init__(object_dim, agent_dim, extra_dim, config)
        self.mix = nets.AttentionBlock(config.hidden, config.heads)
        self.mix_goal_kv = torch.nn.Linear(config.hidden, 4 * config.hidden)

    def tokens(self, obs, extra=None):
        goal_tokens, shared = super().tokens(obs, extra)  # (B, 2, H), (B, N - 1, H)
        kv = torch.cat([nets.own_keys_values(goal_tokens, self.mix_goal_kv), self.mix.kv(shared)], dim=1)  # (B, N + 1, 2H)
        mixed = self.mix(torch.cat([goal_tokens, shared], dim=1), kv)  # (B, N + 1, H)
        return mixed[:, :2], mixed[:, 2:]


def critics_set_encoder(encoder_class):
    """``nets.make_encoder`` for SAC with ``encoder_class`` as the critics' set encoder (the one that
    reads the action); the actor's and the plain encoders as they are."""

    def make_encoder(kind, dims, extra_dim, config):
        if kind == "set" and extra_dim:
            n, d, da = dims
            return encoder_class(d, da, extra_dim, config)
        return nets.make_encoder(kind, dims, extra_dim, config)

    return make_encoder


PLAIN_DISTRIBUTION = nets.Actor.distribution


def grab_sign_encoder(kind, dims, extra_dim, config):
    """``nets.make_encoder`` with the critics' extra input (the action) less its grab column."""
    return nets.make_encoder(kind, dims, extra_dim - 1 if extra_dim else 0, config)


def grab_sign_critic_init(self, encoder, action_dim, config, holding_column=None):
    """``nets.TwinCritic`` whose heads read the velocities and give (Q with the grab off, on)."""
    torch.nn.Module.__init__(self)
    self.encoder, self.holding_column = encoder, holding_column
    d = encoder.out_dim + action_dim - 1
    head = lambda: nets.mlp(d, config.hidden, 2, config.mlp_layers)  # noqa: E731
    self.q1, self.q2 = head(), head()
    self.q1_holding, self.q2_holding = (head(), head()) if holding_column is not None else (None, None)


def grab_sign_critic_forward(self, obs, action):
    """Q1, Q2 of ``action`` (B,) each, the column its grab's sign picks; both columns are kept as
    ``self.both`` (two (B, 2), off then on) for :func:`grab_expectation`."""
    velocity = action[:, :-1]
    x = torch.cat([self.encoder(obs, velocity), velocity], dim=-1)  # (B, F + A - 1)
    self.both = tuple(nets.by_holding(obs, self.holding_column, free, held, x) for free, held in ((self.q1, self.q1_holding), (self.q2, self.q2_holding)))
    on = (action[:, -1] > 0).long().unsqueeze(-1)  # (B, 1)
    return tuple(q.gather(1, on).squeeze(-1) for q in self.both)


def distribution_kept(self, obs):
    """``nets.Actor.distribution``, keeping the last call's Gaussian as ``self.last`` (mu, log_std)."""
    self.last = PLAIN_DISTRIBUTION(self, obs)
    return self.last


def grab_expectation(critic, actor) -> torch.Tensor:
    """The twin critics' mean of p Q_on + (1 - p) Q_off at the actor's last sampled velocities,
    p = P(grab > 0) under the actor's last Gaussian. (B,)"""
    mu, log_std = actor.last
    p_on = 0.5 * (1.0 + torch.erf(mu[:, -1] / (log_std[:, -1].exp() * 2**0.5)))  # (B,)
    q1, q2 = (p_on * q[:, 1] + (1.0 - p_on) * q[:, 0] for q in critic.both)
    return sac.twin_mean(q1, q2)


@torch.no_grad()
def soft_target_grab_sign(ac, batch, reward):
    """``sac.soft_target`` with the next action's grab taken in expectation over its sign."""
    a_next, logp_next = ac.actor(batch.next_obs, generator=ac.generator)
    ac.critic_target(batch.next_obs, a_next)
    return reward + ac.config.gamma * (1.0 - batch.done) * (grab_expectation(ac.critic_target, ac.actor) - ac.alpha * logp_next)


def loss_pi_grab_sign(ac, obs):
    """SAC's actor loss with the grab in expectation over its sign: its probability carries the
    gradient of Q_on - Q_off."""
    action, logp = ac.actor(obs, generator=ac.generator)
    ac.critic(obs, action)
    return (ac.alpha * logp - grab_expectation(ac.critic, ac.actor)).mean(), logp.detach()


PER_ALPHA, PER_BETA, PER_EPS = 0.6, 0.5, 1e-3
PLAIN_ADD = ReplayBuffer.add
PRIORITIZED: dict = {}  # the last SAC batch's buffer, rows and weights, for its loss


def ensure_priorities(buffer: ReplayBuffer) -> None:
    """Every row at priority 1 the first time: a fresh buffer, or one restored from buffer.pt on
    resume, whose priorities were not saved."""
    if not hasattr(buffer, "priority"):
        buffer.priority, buffer.max_priority = np.ones(buffer.capacity), 1.0


def add_with_priority(self, *args, **kwargs):
    """``ReplayBuffer.add``, giving the new row the largest priority so far."""
    row = self.pos
    PLAIN_ADD(self, *args, **kwargs)
    ensure_priorities(self)
    self.priority[row] = self.max_priority


def sample_prioritized(self, batch_size, rng, relabel=0.0, changes=0.0):
    """The agent's batch by priority (the reward model's, with change-rich rows, as it is)."""
    if changes > 0:
        return PLAIN_SAMPLE(self, batch_size, rng, relabel, changes)
    ensure_priorities(self)
    p = self.priority[: self.size] ** PER_ALPHA
    p /= p.sum()
    idx = rng.choice(self.size, size=batch_size, p=p)
    weight = (self.size * p[idx]) ** -PER_BETA
    PRIORITIZED.update(buffer=self, rows=idx, weight=torch.as_tensor(weight / weight.max(), dtype=torch.float32))
    return self._batch(idx, self._goals(idx, rng, relabel))


def loss_q_prioritized(ac, batch, reward):
    """``sac.compute_loss_q`` with each row's squared error weighted, and the rows' priorities set
    to their |TD error|."""
    target = sac.soft_target(ac, batch, reward)
    q1, q2 = ac.critic(batch.obs, batch.action)
    weight = PRIORITIZED["weight"].to(q1.device)
    loss = (weight * (0.5 * (q1 - target) ** 2 + 0.5 * (q2 - target) ** 2)).mean()
    error = (sac.twin_mean(q1, q2) - target).abs().detach().cpu().numpy() + PER_EPS
    buffer = PRIORITIZED["buffer"]
    buffer.priority[PRIORITIZED["rows"]] = error
    buffer.max_priority = max(buffer.max_priority, float(error.max()))
    return loss, {"q1": q1.detach().mean(), "q_target": target.mean()}


def patch(variant: str) -> None:
    if variant == "grab-aux":
        nets.TwinCritic.__init__, nets.TwinCritic.forward = critic_init_with_aux, critic_forward_keeping_features
        sac.compute_loss_q = loss_q_with_aux
    elif variant == "ensemble":
        nets.TwinCritic.__init__, nets.TwinCritic.forward = critic_init_ensemble, critic_forward_ensemble
        sac.compute_loss_q = loss_q_ensemble
    elif variant == "action-in-objects":
        sac.make_encoder = critics_set_encoder(ActionInObjectsEncoder)
    elif variant == "action-in-a":
        sac.make_encoder = critics_set_encoder(ActionInAEncoder)
    elif variant == "self-attention":
        sac.make_encoder = critics_set_encoder(SelfAttentionEncoder)
    elif variant == "wide-critic":
        sac.make_encoder, sac.TwinCritic = make_encoder_wide_with_action, wide_twin_critic
    elif variant == "optimism":
        sac.compute_loss_pi = loss_pi_optimistic
    elif variant == "edge-batches":
        ReplayBuffer.sample = sample_with_edges
    elif variant == "grab-sign":
        sac.make_encoder = grab_sign_encoder
        nets.TwinCritic.__init__, nets.TwinCritic.forward = grab_sign_critic_init, grab_sign_critic_forward
        nets.Actor.distribution = distribution_kept
        sac.soft_target, sac.compute_loss_pi = soft_target_grab_sign, loss_pi_grab_sign
    elif variant == "prioritized":
        ReplayBuffer.add, ReplayBuffer.sample = add_with_priority, sample_prioritized
        sac.compute_loss_q = loss_q_prioritized
    # "plain": coil as it is, for --set alone


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("variant", choices=["grab-aux", "ensemble", "wide-critic", "action-in-objects", "action-in-a", "self-attention", "grab-sign", "prioritized", "optimism", "edge-batches", "plain"], help="plain: no patch (with --set)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--steps", type=int, default=None, help="default: 15,000 (the diagnostic), 150,000 (--campaign)")
    parser.add_argument("--campaign", action="store_true", help="the campaign's 3-object run instead of the grab diagnostic")
    parser.add_argument("--method", default="oracle", help="with --campaign: whose campaign config (oracle, coil-forward, ...)")
    parser.add_argument("--set", dest="overrides", nargs="*", default=[], metavar="SECTION.FIELD=VALUE", help="config changes on top; the runs have one head per network unless net.holding_heads=true (coil's networks)")
    parser.add_argument("--tag", default=None, help="the record's folder; default: the variant")
    parser.add_argument("--table", action="store_true", help="only print the table of the finished runs")
    parser.add_argument("--failures", action="store_true", help="with --campaign: then failures.py --fresh on each finished run, under the patch")
    parser.add_argument("--burials", action="store_true", help="with --campaign: then actor_probe.py --burials on each finished run, under the patch")
    args = parser.parse_args()
    tag = args.tag or args.variant
    args.overrides = [FLAT, *args.overrides]  # as every record here was made, unless --set net.holding_heads=true
    torch.set_num_threads(1)
    patch(args.variant)
    if args.campaign:
        run_dir = lambda seed: CAMPAIGN_OUT / tag / f"3obj-{args.method}-s{seed}"  # noqa: E731
        for seed in [] if args.table else args.seeds:
            campaign_run(seed, args.steps or 150_000, args.method, run_dir(seed), args.overrides)
        print(campaign_table(args.seeds, tag, args.method, run_dir))
        for seed in args.seeds if args.failures else []:
            print()
            report(run_dir(seed), argparse.Namespace(episodes=None, object_scale=None, stochastic=False, fresh=True, field=None))
        if args.burials:
            print(f"\n{BURIALS_HEADER}")
        for seed in args.seeds if args.burials else []:
            print(burials_row(run_dir(seed), burials(run_dir(seed), FRESH_EPISODES)), flush=True)
        return
    if not args.table:
        for seed in args.seeds:
            out = OUT / tag / f"v1-s{seed}"
            print(out.name, diagnosed_run(run_config("v1", seed, args.steps or 15_000, args.overrides, out), out), flush=True)
    print(table(tag))


if __name__ == "__main__":
    main()
