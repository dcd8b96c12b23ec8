"""Reading a reward by state label: the analysis of COIL (AAAI-24), "Analysis of COIL-SF Reward",
Table 1. Magnetic Blocks labels every state relative to the goal (No-Event, Grab-A, Grab-B,
Connect-AB, Connect-AB-Only, Connect-AX, Connect-BX; see ``MagneticBlocksEnv``); a reward that
means "A and B interact" should be highest on Connect-AB(-Only) and low on No-Event and on
connections to the wrong block. Stacking Box has labels of the same kind (Grab-A, Grab-B, Place-AB
for the step A is put on B, Stack-AB while it rests there, Stack-AX, Stack-XB; see
``StackingBoxEnv``). Beside the learned reward, the simulator's exact counterfactual reward per
label (``oracle_samples``) shows what the learned one should have paid.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import torch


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
    from coil.rewards import pilot_play
    from coil.trainer import load_run

    run = load_run(run_dir)
    env = run.eval_env
    names = getattr(env.unwrapped, "LABELS", None)
    if not names:
        raise ValueError(f"{run.config.train.env_id} has no state labels; the analysis needs an env that has them (coil/StackingBox-v0, coil/MagneticBlocks-v0)")
    steps = episodes * env.spec.max_episode_steps
    data = pilot_play(
        env, steps, seed=seed, pilot_fraction=1.0, noise=0.0, oracle_samples=oracle_samples, policy=run.agent.act,
        buffer_config=run.config.buffer, oracle_columns=run.reward.columns,
    )  # counterfactual states of B drawn as the run draws them
    if hasattr(run.reward, "buffer"):
        run.reward.buffer = data  # the run's replay buffer is not in its checkpoint
    batch = data.sample(len(data), np.random.default_rng(seed))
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
