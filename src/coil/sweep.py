"""Campaigns of runs as Ray Tune trials, and their report: the paper's Figure 3 is a grid of
methods x seeds x numbers of objects, each point one :func:`coil.train` run.

:func:`run_sweep` runs such a grid on one machine or on a Ray cluster (issue 31). Each trial is one
run in its own directory ``DIR/<N>obj-<method>-s<seed>/`` (config.json, metrics.csv, checkpoint.pt)
with 1 CPU and 1 torch thread, and reports every evaluation to Tune. Running the same grid again
skips the finished runs, continues the unfinished ones from their checkpoints (as ``coil train
--resume`` does) and starts the new ones; Ctrl-C stops the trials at their last checkpoint.
:func:`write_report` aggregates a folder of runs into a Markdown table, a CSV and a figure.
``coil sweep`` calls both; docs/sweeps.md shows it on a laptop and on a cluster.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import secrets
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path

import numpy as np

from coil.analysis import write_csv
from coil.config import METHODS, RunConfig, TrainConfig
from coil.plots import plot_sweep
from coil.trainer import CHECKPOINT, CONFIG, METRICS, evaluate_run, read_config, read_metrics, read_metrics_rows, train

log = logging.getLogger(__name__)

RAY_TEMP = Path(tempfile.gettempdir()) / "coil-ray"  # Ray's sockets and logs; short, as a socket path has at most 107 bytes
SAMPLED = "eval_stochastic.json"  # a finished run's last checkpoint evaluated with sampled actions
FRESH = "eval_fresh.json"  # ... and on FRESH_EPISODES episodes that training never evaluated on, both policies
FRESH_EPISODES, FRESH_SEED = 200, 50_000
FREE_FIELDS = (("train", "steps"), ("train", "out"))  # what a resumed run may change (see coil.trainer.open_run)


def run_name(num_objects: int | None, method: str, seed: int) -> str:
    return f"{num_objects}obj-{method}-s{seed}"


def grid_points(methods, seeds, objects) -> list[tuple[int | None, str, int]]:
    """(objects, method, seed) of every point of the grid, repeats dropped: every method's first
    seed before any second seed, so that a campaign cut short has all its methods."""
    return [(n, method, seed) for n in dict.fromkeys(objects) for seed in dict.fromkeys(seeds) for method in dict.fromkeys(methods)]


def grid(base: RunConfig, out: Path, points) -> dict[str, RunConfig]:
    """The runs of ``points`` (objects, method, seed) by name: ``base`` with that method, seed and
    number of objects, in ``out/<name>``. Raises ``ValueError`` for an unknown method."""
    out = Path(out).resolve()  # a trial runs in a Ray worker, maybe on another host
    runs = {}
    for n, method, seed in points:
        name = run_name(n, method, seed)
        train_config = dataclasses.replace(base.train, method=method, seed=seed, num_objects=n, out=str(out / name))
        runs[name] = dataclasses.replace(base, train=train_config)
    return runs


def last_step(run_dir: Path) -> int:
    """The step of a run directory's last evaluation (0 if it has none)."""
    if not (Path(run_dir) / METRICS).exists():
        return 0
    rows = read_metrics_rows(run_dir)
    return int(float(rows[-1]["step"])) if rows else 0


def status(config: RunConfig) -> str:
    """What a sweep does with a run: ``finished`` (skip it), ``resume`` (from its checkpoint) or
    ``new`` (from step 0). Raises ``ValueError`` if its directory holds a run of another config."""
    out = Path(config.train.out)
    if not (out / CONFIG).exists():
        return "new"
    saved, given = read_config(out).to_dict(), config.to_dict()
    changed = [
        f"{section}.{key} is {saved[section][key]!r} there, {value!r} here"
        for section, fields in given.items()
        for key, value in fields.items()
        if (section, key) not in FREE_FIELDS and saved[section][key] != value
    ]
    if changed:
        raise ValueError(f"{out} holds a run with another config ({'; '.join(changed)}): give the sweep another --out, or remove that run")
    if last_step(out) >= config.train.steps:
        return "finished"
    return "resume" if (out / CHECKPOINT).exists() else "new"


def run_trial(params: dict, configs: dict[str, dict]) -> None:
    """One Tune trial: the run ``params["run"]``, from its checkpoint if it has one, each evaluation
    reported to Tune; then its last checkpoint with sampled actions (:func:`sampled_success`)."""
    from ray import tune

    config = RunConfig.from_dict(configs[params["run"]])
    resume = (Path(config.train.out) / CHECKPOINT).exists()
    if not resume and last_step(config.train.out) > 0:
        log.warning("%s has evaluations but no checkpoint: it starts again from step 0", config.train.out)
    train(config, resume=resume, on_evaluation=lambda row: tune.report({k: v for k, v in row.items() if v != ""}))
    sampled_success(Path(config.train.out))


def trial_resources(config: RunConfig) -> dict[str, float]:
    """What a trial holds: one CPU per torch thread (one by default), a GPU if it trains on one."""
    return {"cpu": config.train.threads, "gpu": float(config.sac.device == "cuda")}


def start_ray(address: str | None, cpus: int | None) -> None:
    """Join the cluster at ``address`` (``auto``: the one this host belongs to), or else start Ray
    on this machine with ``cpus`` CPUs (default: every core), without dashboard, its files in
    :data:`RAY_TEMP` and a new authentication token in its environment: nothing under the home
    directory. Either way no usage statistics are sent."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    os.environ.setdefault("RAY_CHDIR_TO_TRIAL_DIR", "0")  # trials keep this working directory (a relative --init-from)
    import ray

    if address is not None:
        try:
            ray.init(address=address)  # with the cluster's token (docs/sweeps.md)
        except ConnectionError as err:  # no cluster there, or a token missing
            raise ValueError(f"cannot join the Ray cluster at {address!r}: {err}") from None
        return
    os.environ.setdefault("RAY_AUTH_TOKEN", secrets.token_hex(32))  # else Ray writes one to ~/.ray/auth_token
    ray.init(num_cpus=cpus or os.cpu_count(), include_dashboard=False, _temp_dir=str(RAY_TEMP))


def run_sweep(
    runs: dict[str, RunConfig], storage: Path, address: str | None = None, cpus: int | None = None, time_budget_s: float | None = None
) -> dict:
    """Train every run of ``runs`` that is not finished yet as a Ray Tune trial, Tune's own records
    in ``storage``; ``time_budget_s`` stops every trial at its last checkpoint after that long.
    Returns which runs were skipped, resumed, started, and which are still unfinished or failed
    (name: error). Bad input (a directory holding another run, ``cpus`` with ``address``) raises
    ``ValueError`` before Ray starts."""
    if address is None:
        check_fits(runs, cpus or os.cpu_count())
    elif cpus is not None:
        raise ValueError("--cpus sizes a Ray instance on this machine; a cluster (--address) has its own CPUs")
    states = {name: status(config) for name, config in runs.items()}
    todo = [name for name, state in states.items() if state != "finished"]
    summary = {state: [name for name in runs if states[name] == state] for state in ("finished", "resume", "new")}
    failed = run_trials({name: runs[name] for name in todo}, storage, address, cpus, time_budget_s) if todo else {}
    unfinished = [name for name in todo if last_step(runs[name].train.out) < runs[name].train.steps]
    return {"skipped": summary["finished"], "resumed": summary["resume"], "started": summary["new"], "unfinished": unfinished, "failed": failed}


def check_fits(runs: dict[str, RunConfig], cpus: int) -> None:
    """Raise ``ValueError`` if a run needs more CPUs or GPUs than Ray on this machine has (Tune
    would wait for them for ever)."""
    import torch

    for name, config in runs.items():
        need = trial_resources(config)
        if need["cpu"] > cpus:
            raise ValueError(f"{name} needs {need['cpu']} CPUs (--threads), Ray on this machine has {cpus} (--cpus)")
        if need["gpu"] > torch.cuda.device_count():
            raise ValueError(f"{name} trains on a GPU (--sac-device cuda), this machine has none")


def run_trials(runs: dict[str, RunConfig], storage: Path, address, cpus, time_budget_s) -> dict[str, str]:
    """Run ``runs`` as the trials of one Tune experiment; returns the failed ones' errors by name."""
    import ray
    from ray import tune

    start_ray(address, cpus)
    logging.getLogger("ray.tune.tune").addFilter(without_restore_advice)
    try:
        trainable = tune.with_parameters(run_trial, configs={name: config.to_dict() for name, config in runs.items()})
        tuner = tune.Tuner(
            tune.with_resources(trainable, lambda params: trial_resources(runs[params["run"]])),
            param_space={"run": tune.grid_search(list(runs))},
            tune_config=tune.TuneConfig(
                time_budget_s=time_budget_s,
                trial_name_creator=lambda trial: trial.config["run"],
                trial_dirname_creator=lambda trial: trial.config["run"],
            ),
            run_config=tune.RunConfig(storage_path=str(Path(storage).resolve()), name=time.strftime("sweep-%Y-%m-%d_%H-%M-%S"), verbose=1),
        )
        results = tuner.fit()
    finally:
        ray.shutdown()
    return {result.config["run"]: error_line(result.error) for result in results if result.error}


def without_restore_advice(record: logging.LogRecord) -> bool:
    """On Ctrl-C Tune suggests ``Tuner.restore``; a sweep resumes by running it again instead."""
    return "Tuner.restore" not in record.getMessage()


def error_line(error: BaseException) -> str:
    """A failed trial's error in one line: the run's own exception, not Ray's traceback around it."""
    cause = getattr(error, "cause", None) or error  # a RayTaskError carries the trial's exception
    return " ".join(f"{type(cause).__name__}: {cause}".split())


def cached_record(run_dir: Path, name: str, evaluate: Callable[[], dict | None]) -> dict | None:
    """``evaluate()``'s record of a finished run's last checkpoint, kept in the run directory as
    ``name`` and made again only when that file is missing or older than the run's last step;
    None where ``evaluate`` has nothing to evaluate."""
    cache, steps = run_dir / name, read_config(run_dir).train.steps
    cached = json.loads(cache.read_text()) if cache.exists() else None
    if cached is None or cached["step"] != steps:
        record = evaluate()
        if record is None:
            return None
        cached = {"run": run_dir.name, **record}
        cache.write_text(json.dumps(cached, indent=2) + "\n")
    return cached


def sampled_success(run_dir: Path) -> float:
    """A finished run's final success rate with actions sampled from its policy instead of taking
    its mean (``coil eval --stochastic`` on the run's evaluation episodes), cached in the run
    directory as ``eval_stochastic.json`` for the checkpoint's step, the run's last."""
    run_dir = Path(run_dir)
    return cached_record(run_dir, SAMPLED, lambda: evaluate_run(run_dir, deterministic=False))["success_rate"]


def fresh_success(run_dir: Path) -> tuple[float, float] | None:
    """A finished run's final success rate on ``FRESH_EPISODES`` episodes from seeds that training
    never used (``coil eval --episodes 200 --first-seed 50000``), deterministic and sampled,
    cached as ``eval_fresh.json``; None where the checkpoint is gone and nothing is cached."""
    run_dir = Path(run_dir)

    def evaluate() -> dict | None:
        if not (run_dir / CHECKPOINT).exists():
            return None
        records = {policy: evaluate_run(run_dir, FRESH_EPISODES, policy == "deterministic", first_seed=FRESH_SEED) for policy in ("deterministic", "sampled")}
        return {"step": records["sampled"]["step"], "episodes": FRESH_EPISODES, "first_seed": FRESH_SEED, **{p: r["success_rate"] for p, r in records.items()}}

    cached = cached_record(run_dir, FRESH, evaluate)
    return None if cached is None else (cached["deterministic"], cached["sampled"])


def write_report(runs_dir: Path, stem: Path, title: str, command: str, methods=METHODS, fresh: bool = False) -> str | None:
    """Aggregate every run in ``runs_dir`` into ``<stem>.csv`` (every evaluation), ``<stem>.md``
    (per number of objects and method: seeds finished, seeds under way, final, best and
    sampled-action success) and ``<stem>.png`` (:func:`coil.plots.plot_sweep`; ``methods`` fixes the
    colours). ``command`` is what produced it; ``fresh`` adds the final checkpoints on 200 episodes
    training never used (:func:`fresh_success`). Returns the table, or None if there are no runs yet."""
    paths = sorted(p for p in Path(runs_dir).glob("*obj-*-s*") if (p / METRICS).exists())
    runs = {path: (read_config(path).train, read_metrics(path)) for path in paths}  # each metrics.csv read once
    rows = [evaluation_row(config, r) for config, metrics in runs.values() for r in metrics]
    if not rows:
        return None
    stem = Path(stem)
    write_csv(rows, stem.parent / f"{stem.name}.csv")
    table = summary_table(runs, fresh)
    scales = {config.object_scale for config, _ in runs.values()}
    size = f", objects {scales.pop():g} times the default size" if scales != {1.0} and len(scales) == 1 else ""
    episodes = max(config.eval_episodes for config, _ in runs.values())
    stem.parent.joinpath(f"{stem.name}.md").write_text(
        f"{title}{size}, evaluation success rate ({episodes} episode{'s' * (episodes != 1)}, deterministic policy, random goals);\n"
        "success columns over the finished seeds (their last evaluation, their best one, and the last checkpoint evaluated\n"
        "with actions sampled from the policy"
        + (f", then on {FRESH_EPISODES} episodes from seeds training never used, deterministic / sampled" if fresh else "")
        + "); seeds still training show their latest evaluation.\n"
        f"Produced by `{command}`.\n\n{table}\n"
    )
    plot_sweep(runs, stem.parent / f"{stem.name}.png", title, methods)
    return table


def evaluation_row(config: TrainConfig, r: dict[str, float]) -> dict:
    """One evaluation of a run, as the report's CSV holds it."""
    return {
        "objects": config.num_objects,
        "method": config.method,
        "seed": config.seed,
        "step": int(r["step"]),
        "success_rate": r["success_rate"],
        "interaction_fraction": r["interaction_fraction"],
        "holding_a_fraction": r.get("holding_a_fraction", ""),  # runs from before it was logged lack it
        "wall_s": r["wall_s"],
    }


def summary_table(runs: dict[Path, tuple[TrainConfig, list[dict]]], fresh: bool = False) -> str:
    """The report's Markdown table: a row per (objects, method) over its runs with an evaluation
    (``runs``: each run's train config and evaluations); ``fresh``: with the fresh-episode column."""
    groups = defaultdict(list)  # (objects, method) -> [(config, run directory, success rates, last step)]
    for path, (config, metrics) in runs.items():
        if metrics:
            groups[(config.num_objects, config.method)].append((config, path, [r["success_rate"] for r in metrics], int(metrics[-1]["step"])))
    lines = [
        "| objects | method | seeds finished | under way (seed: step, success) | final success (mean, min-max) | best success (mean) | final, sampled actions |"
        + (f" final, {FRESH_EPISODES} fresh episodes: deterministic (min-max) / sampled |" if fresh else ""),
        "|---|---|---|---|---|---|---|" + ("---|" if fresh else ""),
    ]
    for (n, method), members in sorted(groups.items(), key=lambda item: (item[0][0] or 0, item[0][1])):
        done = [(path, curve) for config, path, curve, step in members if step >= config.steps]
        running = ", ".join(f"s{config.seed}: {step:,}, {curve[-1]:.2f}" for config, _, curve, step in members if step < config.steps) or "-"
        finals, bests = [c[-1] for _, c in done], [max(c) for _, c in done]
        sampled = [sampled_success(path) for path, _ in done]
        final = f"{np.mean(finals):.2f} ({min(finals):.2f}-{max(finals):.2f})" if done else "-"
        best = f"{np.mean(bests):.2f}" if done else "-"
        mean_sampled = f"{np.mean(sampled):.2f}" if sampled else "-"
        line = f"| {n} | {method} | {len(done)} | {running} | {final} | {best} | {mean_sampled} |"
        if fresh:
            scores = [f for f in (fresh_success(path) for path, _ in done) if f is not None]
            det = [f[0] for f in scores]
            line += f" {np.mean(det):.3f} ({min(det):.3f}-{max(det):.3f}) / {np.mean([f[1] for f in scores]):.3f} |" if scores else " - |"
        lines.append(line)
    return "\n".join(lines)
