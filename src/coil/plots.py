"""Success curves of runs, as in COIL (AAAI-24), Figure 3: the figures of ``coil train``, ``coil plot``
and ``coil sweep``, drawn with matplotlib without a display."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np

from coil.config import METHODS, TrainConfig
from coil.trainer import read_config, read_metrics


def run_label(train: TrainConfig) -> str:
    """How a run is named in plots: method, env, objects (and size, fine-tuning when not default)."""
    scale = f", scale {train.object_scale:g}" if train.object_scale != 1.0 else ""
    tuned = ", fine-tuned" if train.init_from is not None else ""
    return f"{train.method} ({train.env_id.split('/')[-1]}, {train.num_objects} objects{scale}{tuned})"


def run_curves(run_dirs: list[Path], labels: list[str] | None = None) -> dict[str, list[list[dict]]]:
    """The evaluations (metrics.csv rows) of every run, grouped by label: ``labels``, one per run, or
    else :func:`run_label`."""
    curves = defaultdict(list)
    for i, run_dir in enumerate(run_dirs):
        curves[labels[i] if labels is not None else run_label(read_config(run_dir).train)].append(read_metrics(run_dir))
    return curves


def draw_curves(ax, curves: dict[str, list[list[dict]]], colors: dict[str, str] | None = None) -> None:
    """Success rate against steps on ``ax``: per label of ``curves`` (:func:`run_curves`), the mean
    over its runs (seeds) and a band from the lowest to the highest; ``colors`` fixes a label's
    colour (so that several panels agree)."""
    for label, runs in sorted(curves.items()):
        runs = [rows for rows in runs if rows]  # the runs with an evaluation
        if not runs:
            continue
        length = min(len(rows) for rows in runs)
        steps = np.array([r["step"] for r in runs[0][:length]])
        values = np.array([[r["success_rate"] for r in rows[:length]] for rows in runs])  # (seeds, evals)
        line = ax.plot(steps, values.mean(0), color=(colors or {}).get(label), label=f"{label}, {len(runs)} seed{'s' * (len(runs) > 1)}")[0]
        if len(runs) > 1:
            ax.fill_between(steps, values.min(0), values.max(0), color=line.get_color(), alpha=0.2)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("evaluation success rate")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)


def plot_runs(run_dirs: list[Path], png: Path, labels: list[str] | None = None) -> Path:
    """Success curves of runs (see :func:`draw_curves`) to a PNG."""
    fig, axes = _panels(1, (6.5, 4))
    draw_curves(axes[0], run_curves(run_dirs, labels))
    return _save(fig, png)


def plot_sweep(runs: dict[Path, tuple[TrainConfig, list[dict]]], png: Path, title: str, methods=METHODS) -> Path:
    """One panel per number of objects (the paper's Figure 3 layout), one curve per method, the
    mean over its seeds with a band from the lowest to the highest; ``runs``: each run's train
    config and evaluations; ``methods`` fixes each method's colour in every panel."""
    panels = defaultdict(lambda: defaultdict(list))  # objects -> method -> [evaluations of each seed]
    for config, metrics in runs.values():
        panels[config.num_objects][config.method].append(metrics)
    steps = max(config.steps for config, _ in runs.values())  # the longest run's target
    colors = {method: f"C{i}" for i, method in enumerate(dict.fromkeys([*methods, *METHODS]))}
    scales = {config.object_scale for config, _ in runs.values()}
    size = f", objects {scales.pop():g}x" if scales != {1.0} and len(scales) == 1 else ""
    fig, axes = _panels(len(panels), (6.5, 4.2))
    for ax, (n, curves) in zip(axes, sorted(panels.items(), key=lambda item: item[0] or 0)):
        draw_curves(ax, curves, colors)
        ax.set_xlim(0, steps * 1.02)
        ax.set_title(f"{title}, {n} objects{size}")
    return _save(fig, png)


def _panels(count: int, size: tuple[float, float]):
    """A figure of ``count`` panels side by side (sharing the y axis), each ``size`` inches."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, count, figsize=(size[0] * count, size[1]), sharey=True, squeeze=False)
    return fig, axes[0]


def _save(fig, png: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    Path(png).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=120)
    plt.close(fig)
    return Path(png)
