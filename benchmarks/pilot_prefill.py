"""Diagnostic (not a method: the pilot knows the goal): COIL-Forward, default settings, 3 objects,
60,000 steps, its replay buffer prefilled with N transitions of the scripted pilot's noisy episodes
(half pilot with action noise 0.3, half random) before training. If success then rises fast, the
plateau without it is exploration (discovering A onto B). Measured 2026-12-14 (N = 20,000, one
seed): 0.08 at 5k, 0.42 at 20k, 0.58 at 30k, 0.76 at 60k. Usage::

    python benchmarks/pilot_prefill.py OUT_DIR N
"""

from __future__ import annotations

import sys

import coil.trainer
from coil.buffer import ReplayBuffer
from coil.config import RunConfig
from coil.rewards import pilot_play


def prefilled_run(transitions: int) -> type:
    class PrefilledRun(coil.trainer.Run):
        """A run whose replay buffer starts with the pilot's transitions."""

        def __init__(self, config):
            super().__init__(config)
            data = pilot_play(self.env, transitions, seed=777, pilot_fraction=0.5, noise=0.3, oracle_samples=0)
            n = len(data)
            for name in ReplayBuffer.ARRAYS:
                getattr(self.buffer, name)[:n] = getattr(data, name)[:n]
            self.buffer.pos, self.buffer.size = n, n
            print(f"prefilled {n} transitions, {int(data.reward[:n].sum())} with A on B", flush=True)

    return PrefilledRun


if __name__ == "__main__":
    coil.trainer.Run = prefilled_run(int(sys.argv[2]))  # train() builds its run through the module's Run
    config = RunConfig.from_dict({"train": {"steps": 60_000, "eval_every": 5_000, "out": sys.argv[1], "num_objects": 3}})
    print(coil.trainer.train(config))
