"""Probe (issue 30): does the oracle stop parking beside A when holding A pays as COIL-Forward's reward pays it?

``shaping_probe.py`` found that COIL-Forward's learned reward, while it learns, pays holding A
about half of what A resting on B gets (0.50 at 15,000 steps, 1.53 at 2,500, 2 seeds), where the
exact counterfactual reward pays 0.13: the step into A, which the oracle's critic prices at
nothing at its parks, is paid at once. If that is why the oracle parks and COIL-Forward hardly
does, the oracle with holding A paid so should park less. This trains the oracle on the grab
diagnostic (``grab_diagnostic.py``: 2 boxes side by side, 15,000 steps) with ``HOLD_PAY`` added to
the exact reward of every transition after which A is held (A's ``held`` column; 0.5 in the exact
reward's own units, where A resting on B gets 1.04 and holding A 0.14 on the pilot's transitions),
and writes the diagnostic's record (``result.json``: 200 fresh episodes both ways, the failures,
the aim) under ``experiments/results/grab_diagnostic/hold-pay/``. The oracle without it, the
same seeds and steps, is the plain diagnostic (``--tag oracle-15k``). Not a config option: the
exact reward is the oracle's definition.

``--campaign`` asks whether it moves the full task's plateau too, not only the diagnostic's speed:
it trains the campaign's 3-object oracle (the campaign before the heads split by holding,
``benchmarks/results/stacking_box_flat_heads_runs/3obj-oracle-sSEED``: its config but for the step count and the buffer file) with the same patch, into
``experiments/results/hold_probe/3obj-sSEED/``; a finished run's 200 fresh episodes are
``coil.sweep.fresh_success``'s, as the campaign's report reads them, and its evaluations every 5,000
steps sit beside the campaign oracle's own. Usage::

    python experiments/hold_probe.py --seeds 0 1 [--steps 15000]
    python experiments/grab_diagnostic.py --env v1 --seeds 0 1 --tag oracle-15k   # the oracle as it is
    python experiments/hold_probe.py --campaign --seeds 0 --steps 60000           # one process per seed
    python experiments/failures.py experiments/results/hold_probe/3obj-s0 --fresh  # how its failures fail
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import torch
from grab_diagnostic import OUT, diagnosed_run, run_config, table, with_overrides

from coil import rewards
from coil.envs import stacking_box as sb
from coil.sweep import fresh_success
from coil.trainer import CHECKPOINT, read_config, read_metrics, train

CAMPAIGN_RUNS = Path(__file__).resolve().parents[1] / "benchmarks" / "results" / "stacking_box_flat_heads_runs"  # the campaign these probes were measured beside
CAMPAIGN_OUT = Path(__file__).resolve().parent / "results" / "hold_probe"

HOLD_PAY = 0.5  # added while A is held: 0.5 + 0.14 against 1.04 on A, about the learned reward's share
HELD = sb.OBJECT_COLUMNS.index("held")
EXACT_RAW = rewards.Oracle.raw


def raw_with_hold_pay(self, batch):
    """The exact reward plus ``HOLD_PAY`` where A is held after the step."""
    rows = torch.arange(len(batch.goal), device=batch.goal.device)
    held_a = batch.next_objects[rows, batch.goal[:, 0], HELD] > 0.5
    return EXACT_RAW(self, batch) + HOLD_PAY * held_a.float()


def campaign_run(seed: int, steps: int, method: str = "oracle", out: Path | None = None, overrides: tuple[str, ...] = ()) -> Path:
    """Train the campaign's 3-object run of ``method`` and ``seed`` (its config but for the step
    count, the out folder, no buffer file, then any ``SECTION.FIELD=VALUE`` of ``overrides``, such
    as ``train.save_buffer=true`` for ``burial_fit.py``) with whatever patch is in force, up to
    ``steps`` (resumable), into ``out`` (this probe's folder by default); its directory."""
    config = read_config(CAMPAIGN_RUNS / f"3obj-{method}-s{seed}")
    out = out or CAMPAIGN_OUT / f"3obj-s{seed}"
    config = dataclasses.replace(config, train=dataclasses.replace(config.train, steps=steps, out=str(out), save_buffer=False))
    config = with_overrides(config, list(overrides))
    train(config, resume=(out / CHECKPOINT).exists())
    return out


def campaign_table(seeds: list[int], label: str = "holding A paid", method: str = "oracle", run_dir=lambda seed: CAMPAIGN_OUT / f"3obj-s{seed}") -> str:
    """The patched runs' evaluations (``run_dir(seed)``) beside the campaign run's of the same
    method and seed at the same steps, and their fresh success where finished."""
    lines = [f"| seed | step | campaign {method} (50 episodes) | {label} (50 episodes) |", "|---|---|---|---|"]
    for seed in seeds:
        out = run_dir(seed)
        if not out.exists():
            continue
        plain = {int(r["step"]): r["success_rate"] for r in read_metrics(CAMPAIGN_RUNS / f"3obj-{method}-s{seed}")}
        rows = read_metrics(out)
        lines += [f"| {seed} | {int(r['step'])} | {plain.get(int(r['step']), '-')} | {r['success_rate']} |" for r in rows]
        if rows and rows[-1]["step"] >= read_config(out).train.steps and (fresh := fresh_success(out)) is not None:
            lines.append(f"| {seed} | fresh, 200 episodes (det / sampled) | - | {fresh[0]:.3f} / {fresh[1]:.3f} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--steps", type=int, default=None, help="default: 15,000 (the diagnostic), 150,000 (--campaign)")
    parser.add_argument("--campaign", action="store_true", help="the campaign's 3-object oracle instead of the grab diagnostic")
    parser.add_argument("--table", action="store_true", help="only print the table of the finished runs")
    args = parser.parse_args()
    torch.set_num_threads(1)
    rewards.Oracle.raw = raw_with_hold_pay
    if args.campaign:
        for seed in [] if args.table else args.seeds:
            campaign_run(seed, args.steps or 150_000)
        print(campaign_table(args.seeds))
        return
    if not args.table:
        for seed in args.seeds:
            out = OUT / "hold-pay" / f"v1-s{seed}"
            print(out.name, diagnosed_run(run_config("v1", seed, args.steps or 15_000, [], out), out), flush=True)
    print(table("hold-pay"))


if __name__ == "__main__":
    main()
