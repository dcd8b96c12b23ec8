"""Diagnostic (not a method: the pilot knows the goal): COIL-Forward, default settings, 3 objects,
its replay buffer prefilled with N transitions of the scripted pilot's noisy episodes before
training. If success then rises fast, the plateau without it is exploration (discovering A onto B).
Measured 2026-12-14 (N = 20,000, one seed): 0.08 at 5k, 0.42 at 20k, 0.58 at 30k, 0.76 at 60k.

    python benchmarks/pilot_prefill.py OUT_DIR N
"""
import sys
import coil.trainer as T
from coil.config import RunConfig
from coil.rewards import pilot_play
from coil.buffer import ReplayBuffer

N_PILOT = int(sys.argv[2])

class Prefilled(T.Run):
    def __init__(self, config):
        super().__init__(config)
        data = pilot_play(self.env, N_PILOT, seed=777, pilot_fraction=0.5, noise=0.3, oracle_samples=0)
        n = len(data)
        for name in ReplayBuffer.ARRAYS:
            getattr(self.buffer, name)[:n] = getattr(data, name)[:n]
        self.buffer.pos, self.buffer.size = n, n
        print("prefilled", n, "successful steps", int(data.reward[:n].sum()), flush=True)

T.Run = Prefilled
cfg = RunConfig.from_dict({"train": {"steps": 60000, "eval_every": 5000, "out": sys.argv[1], "num_objects": 3}})
print(T.train(cfg))
