"""Reading a reward by state label: the analysis of COIL (AAAI-24), "Analysis of COIL-SF Reward",
Table 1. Magnetic Blocks labels every state relative to the goal (No-Event, Grab-A, Grab-B,
Connect-AB, Connect-AB-Only, Connect-AX, Connect-BX; see ``MagneticBlocksEnv``); a reward that
means "A and B interact" should be highest on Connect-AB(-Only) and low on No-Event and on
connections to the wrong block.
"""

from __future__ import annotations

import numpy as np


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
    lines = ["| label | transitions | mean reward | ratio to highest |", "|---|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['label']} | {r['count']} | {r['mean_reward']:.4g} | {r['ratio_to_max']:.3f} |")
    return "\n".join(lines)
