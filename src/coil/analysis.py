"""Reading a reward: data in which the goal interaction happens (a scripted pilot's episodes, with
the exact counterfactual reward and the state labels of every transition), the rank correlation of
a learned reward with the exact one, and the analysis of COIL (AAAI-24), "Analysis of COIL-SF
Reward", Table 1: the mean reward per state label, relative to the goal (A, B) (the labels of
``MagneticBlocksEnv`` and ``StackingBoxEnv``). A reward that means "A and B interact" should be
highest on Connect-AB(-Only) and low on No-Event and on connections to the wrong block; beside it,
the simulator's exact counterfactual reward per label (``oracle_samples``) shows what it should pay.
"""

from __future__ import annotations

import copy
import csv
import dataclasses
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from coil.buffer import Obs, ReplayBuffer, object_columns
from coil.config import BufferConfig
from coil.envs.pilots import pilot_for
from coil.rewards import counterfactual_rows, oracle_reward


def pilot_play(
    env,
    steps: int,
    seed: int = 0,
    pilot_fraction: float = 0.6,
    noise: float = 0.3,
    oracle_samples: int = 4,
    policy: Callable[[dict], np.ndarray] | None = None,
    buffer_config: BufferConfig | None = None,
) -> ReplayBuffer:
    """Transitions in which the goal interaction happens: each episode is played either by the env's
    scripted pilot with Gaussian action noise (probability ``pilot_fraction``; the first always is)
    or by uniformly random actions. A new goal every episode, as in training. ``policy`` (a function
    of one observation, e.g. a trained agent's ``act``) plays instead of the scripted pilot.

    Besides the usual arrays, ``buffer.extras`` holds per transition: ``"oracle"``, the simulator's
    exact counterfactual reward over ``oracle_samples`` states of B (omitted when 0; it steps a
    scratch copy of the env that many extra times), ``"onset"``, True on the step where A and B
    start to interact (A put on B, A connected to B), ``"held_a"``, True while A is held after
    the step, and for envs with state labels (both of coil's) ``"labels"``, the labels of the
    state after the step in the order of ``env.unwrapped.LABELS``. ``buffer_config`` (its capacity
    replaced by ``steps``) sets how counterfactual states of B are drawn, for the oracle here and
    for rewards later computed on the returned buffer (a run's own, in ``coil analyze``). The data
    the tutorials and the reward tests judge learned rewards on."""
    extras = {"onset": ((), np.bool_), "held_a": ((), np.bool_)}
    labels = getattr(env.unwrapped, "LABELS", None)
    if labels:
        extras["labels"] = ((len(labels),), np.bool_)
    if oracle_samples:
        extras["oracle"] = ((), np.float32)
        scratch = gym.make(env.spec.id, **env.spec.kwargs) if env.spec is not None else copy.deepcopy(env)
    config = dataclasses.replace(buffer_config or BufferConfig(), capacity=steps)
    buffer = ReplayBuffer.for_spaces(env.observation_space, env.action_space, config, extras=extras, object_columns=object_columns(env))
    pilot, rng = policy or pilot_for(env), np.random.default_rng(seed)
    low, high = env.action_space.low, env.action_space.high
    obs, info = env.reset(seed=seed)
    use_pilot = True
    for _ in range(steps):
        action = pilot(obs) + rng.normal(0.0, noise, low.shape) if use_pilot else rng.uniform(low, high)
        action = np.clip(action, low, high).astype(np.float32)
        a, b = (int(g) for g in obs["goal"])
        state = env.unwrapped.get_state() if oracle_samples else None
        next_obs, reward, terminated, truncated, next_info = env.step(action)
        row = {"onset": bool(next_info["is_success"] and not info["is_success"]), "held_a": next_info["held"] == a}
        if labels:
            row["labels"] = [next_info["labels"][name] for name in labels]
        if oracle_samples:
            cf = counterfactual_rows(buffer, obs, oracle_samples, rng)
            row["oracle"] = oracle_reward(scratch, state, action, next_obs, a, b, cf, config.move_held)
        buffer.add(obs, action, reward, next_obs, terminated, row)
        obs, info = next_obs, next_info
        if terminated or truncated:
            obs, info = env.reset()
            use_pilot = rng.random() < pilot_fraction
    return buffer


def pilot_policy(env) -> Callable[[Obs], torch.Tensor]:
    """The env's scripted pilot as a batched policy of observation tensors, in env units: the
    ``policy`` a successor-feature reward learns under (in place of the agent's) when the data
    comes from :func:`pilot_play`."""
    pilot = pilot_for(env)

    def policy(obs: Obs) -> torch.Tensor:
        rows = zip(obs.objects.cpu().numpy(), obs.agent.cpu().numpy(), obs.goal.cpu().numpy())
        actions = [pilot({"objects": objects, "agent": agent, "goal": goal}) for objects, agent, goal in rows]
        return torch.as_tensor(np.array(actions), dtype=torch.float32, device=obs.objects.device)

    return policy


def spearman(x, y) -> float:
    """Spearman rank correlation (average ranks for ties): how well a learned reward orders
    transitions the way the oracle does."""
    def ranks(v):
        v = np.asarray(v, dtype=np.float64)
        order = np.argsort(v, kind="mergesort")
        r = np.empty(len(v))
        r[order] = np.arange(len(v))
        _, inverse, counts = np.unique(v, return_inverse=True, return_counts=True)
        sums = np.bincount(inverse, weights=r)
        return (sums / counts)[inverse]  # every tied value gets the mean of its ranks

    rx, ry = ranks(x), ranks(y)
    rx, ry = rx - rx.mean(), ry - ry.mean()
    denom = np.sqrt((rx**2).sum() * (ry**2).sum())
    return float((rx * ry).sum() / denom) if denom > 0 else 0.0


def reward_by_label(rewards: np.ndarray, labels: np.ndarray, names: tuple[str, ...]) -> list[dict]:
    """Mean reward of the transitions whose state carries each label, and its ratio to the highest
    mean. ``rewards`` (T,), ``labels`` (T, L) bool with columns ``names``. Labels overlap (a state
    can be Grab-A and Connect-AB); a label no transition carries gets count 0 and NaN."""
    rewards, labels = np.asarray(rewards, dtype=np.float64), np.asarray(labels, dtype=bool)
    if labels.shape != (len(rewards), len(names)):
        raise ValueError(f"labels must have shape ({len(rewards)}, {len(names)}), got {labels.shape}")
    means = [float(rewards[labels[:, k]].mean()) if labels[:, k].any() else float("nan") for k in range(len(names))]
    top = np.nanmax(means) if not np.all(np.isnan(means)) else float("nan")
    return [
        {"label": name, "count": int(labels[:, k].sum()), "mean_reward": mean, "ratio_to_max": mean / top if top > 0 else float("nan")}
        for k, (name, mean) in enumerate(zip(names, means))
    ]


def format_table(rows: list[dict]) -> str:
    """The rows of :func:`reward_by_label` as a Markdown table."""
    oracle = "mean_oracle" in rows[0]
    lines = ["| label | transitions | mean reward | ratio to highest |" + (" exact counterfactual reward |" if oracle else ""),
             "|---|---:|---:|---:|" + ("---:|" if oracle else "")]
    for r in rows:
        exact = f" {r['mean_oracle']:.4g} |" if oracle else ""
        lines.append(f"| {r['label']} | {r['count']} | {r['mean_reward']:.4g} | {r['ratio_to_max']:.3f} |{exact}")
    return "\n".join(lines)


def analyze_run(run_dir: Path, episodes: int = 20, seed: int = 20_000, oracle_samples: int = 0) -> list[dict]:
    """Table 1 for a trained run: its policy (stochastic, as in training) plays ``episodes``
    episodes with random goals on the run's env, and the run's own learned reward (before
    normalisation, which would divide every label by the same number) is averaged per label of
    the state each transition leads to. Counterfactual states of B come from those episodes. With
    ``oracle_samples`` K > 0 each row also gets ``mean_oracle``: the simulator's exact
    counterfactual reward over K states of B, per label (unnormalised, like the learned one)."""
    from coil.trainer import load_run

    run = load_run(run_dir)
    env = run.eval_envs[0]
    names = getattr(env.unwrapped, "LABELS", None)
    if not names:
        raise ValueError(f"{run.config.train.env_id} has no state labels; the analysis needs an env that has them (coil/StackingBox-v1, coil/MagneticBlocks-v0)")
    steps = episodes * env.spec.max_episode_steps
    data = pilot_play(
        env, steps, seed=seed, pilot_fraction=1.0, noise=0.0, oracle_samples=oracle_samples, policy=run.agent.act,
        buffer_config=run.config.buffer,
    )  # counterfactual states of B drawn as the run draws them
    if hasattr(run.reward, "buffer"):
        run.reward.buffer = data  # the run's replay buffer is not in its checkpoint
    batch = data.all_transitions()
    with torch.no_grad():
        rewards = run.reward.raw(batch).cpu().numpy()
    labels = batch.extras["labels"].numpy()
    rows = reward_by_label(rewards, labels, tuple(names))
    if oracle_samples:
        exact = reward_by_label(batch.extras["oracle"].numpy(), labels, tuple(names))
        rows = [{**row, "mean_oracle": e["mean_reward"]} for row, e in zip(rows, exact)]
    return rows


def write_csv(rows: list[dict], path: Path) -> Path:
    with Path(path).open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return Path(path)
