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
exact reward is the oracle's definition. Usage::

    python experiments/hold_probe.py --seeds 0 1 [--steps 15000]
    python experiments/grab_diagnostic.py --env v1 --seeds 0 1 --tag oracle-15k   # the oracle as it is
"""

from __future__ import annotations

import argparse
import json

import torch
from grab_diagnostic import OUT, diagnose, run_config, table

from coil import rewards
from coil.envs import stacking_box as sb
from coil.trainer import CHECKPOINT, train

HOLD_PAY = 0.5  # added while A is held: 0.5 + 0.14 against 1.04 on A, about the learned reward's share
HELD = sb.OBJECT_COLUMNS.index("held")
EXACT_RAW = rewards.Oracle.raw


def raw_with_hold_pay(self, batch):
    """The exact reward plus ``HOLD_PAY`` where A is held after the step."""
    rows = torch.arange(len(batch.goal), device=batch.goal.device)
    held_a = batch.next_objects[rows, batch.goal[:, 0], HELD] > 0.5
    return EXACT_RAW(self, batch) + HOLD_PAY * held_a.float()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--steps", type=int, default=15_000)
    parser.add_argument("--table", action="store_true", help="only print the table of the finished runs")
    args = parser.parse_args()
    if not args.table:
        torch.set_num_threads(1)
        rewards.Oracle.raw = raw_with_hold_pay
        for seed in args.seeds:
            out = OUT / "hold-pay" / f"v1-s{seed}"
            if not (out / "result.json").exists():
                train(run_config("v1", seed, args.steps, [], out), resume=(out / CHECKPOINT).exists())
                (out / "result.json").write_text(json.dumps(diagnose(out), indent=2) + "\n")
            print(out.name, json.loads((out / "result.json").read_text()), flush=True)
    print(table("hold-pay"))


if __name__ == "__main__":
    main()
