"""Probe (issue 29): what ``torch.compile`` would give coil's training step on the CPU.

One training step (the reward model's update, then SAC's, COIL-Forward on Stacking Box with 3
objects, every default, one thread) after 1,500 collected steps, timed in three ways, each in a
fresh process, alternating:

- ``eager``: the library as it is;
- ``modules``: every set-attention encoder and every MLP head compiled in place (``Module.compile``);
- ``losses``: ``compute_loss_q``, ``compute_loss_pi`` and the reward's ``loss`` and ``raw`` compiled as
  whole functions. Dynamo cannot trace a ``torch.Generator`` argument, so for this timing the actor
  draws its noise from torch's global generator (the results are then not the seeded ones).

Prints and writes the milliseconds per step and the seconds until the first 50 steps are done
(compilation included; inductor's cache in /tmp makes a second run's compile shorter)::

    python experiments/compile_probe.py [--rounds 2] [--out experiments/results/compile_probe.json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

MODES = ("eager", "modules", "losses")


def one(mode: str, steps: int = 200) -> dict:
    import torch

    import coil.nets as nets
    import coil.sac as sac
    from coil.config import RunConfig, TrainConfig
    from coil.trainer import Run

    torch.set_num_threads(1)
    run = Run(RunConfig(train=TrainConfig(steps=10**6, eval_every=10**9, eval_episodes=1, threads=1, out=tempfile.mkdtemp() + "/run")))
    obs, _ = run.env.reset(seed=0)
    for _ in range(1500):
        obs, done = run.collect(obs, run.env.action_space.sample())
        obs = run.env.reset()[0] if done else obs

    def update():
        run.reward.update(run.sample(for_model=True))
        run.agent.update(run.sample(), run.reward)

    start = time.perf_counter()
    if mode == "modules":
        roots = (run.agent.critic, run.agent.critic_target, run.agent.actor, run.reward)
        encoders = [m for r in roots for m in r.modules() if isinstance(m, nets.SetEncoder)]
        inside = {id(m) for e in encoders for m in e.modules()}
        heads = [m for r in roots for m in r.modules() if isinstance(m, torch.nn.Sequential) and id(m) not in inside]
        for m in encoders + heads:
            m.compile(dynamic=False)
    elif mode == "losses":
        sample = nets.Actor.forward

        def forward(self, features, deterministic=False, generator=None):  # noqa: ARG001 (the generator is dropped)
            return sample(self, features, deterministic, None)

        nets.Actor.forward = forward
        sac.compute_loss_q = torch.compile(sac.compute_loss_q, dynamic=False)
        sac.compute_loss_pi = torch.compile(sac.compute_loss_pi, dynamic=False)
        run.reward.loss = torch.compile(run.reward.loss, dynamic=False)
        run.reward.raw = torch.compile(run.reward.raw, dynamic=False)
    for _ in range(50):
        update()
    first = time.perf_counter() - start
    start = time.perf_counter()
    for _ in range(steps):
        update()
    return {"ms_per_step": (time.perf_counter() - start) / steps * 1e3, "first_50_steps_s": first}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "compile_probe.json")
    parser.add_argument("--one", choices=MODES, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        print(json.dumps(one(args.one)))
        return
    results = {m: [] for m in MODES}
    for _ in range(args.rounds):
        for mode in MODES:
            out = subprocess.run([sys.executable, __file__, "--one", mode], check=True, capture_output=True, text=True)
            results[mode].append(json.loads(out.stdout.strip().splitlines()[-1]))
            print(mode, results[mode][-1], flush=True)
    summary = {m: {k: round(statistics.median(r[k] for r in results[m]), 2) for k in results[m][0]} for m in MODES}
    summary["command"] = f"python experiments/compile_probe.py --rounds {args.rounds}"
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
