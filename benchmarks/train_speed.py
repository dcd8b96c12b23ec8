"""Training speed of the whole pipeline: environment steps per second of ``coil.train``.

For COIL-Forward, COIL-SF and SAC alone (``--method extrinsic``: the env's reward, no reward
model) on Stacking Box with 3 objects and every default (batch 256, ``SACConfig.updates_per_step``
updates per env step, K = 4 counterfactuals), on one torch thread. A rate is ``N / (t(W + 2N) - t(W + N))`` (t: the process's CPU
time, which other jobs on the machine do not inflate) for two runs of
``coil.train`` of W + N and W + 2N steps (W = the 1,000 warm-up steps), so that set-up, warm-up and
the final evaluation cancel. Beside it, in the same process: the arithmetic of one training step
(``torch.utils.flop_counter.FlopCounterMode`` over acting and the updates of one env step), the
GFLOP/s that achieves, and the machine's single-thread float32 matmul rate at these shapes
(1024x64 @ 64x64), the arithmetic's ceiling. Optionally (``--sb3``, the ``bench`` extra) SAC
alone against Stable-Baselines3's SAC on Stacking Box with 4 objects. Usage::

    python benchmarks/train_speed.py [--steps 1000] [--rounds 2] [--methods coil-forward ...] [--baseline PYTHON] [--sb3] [--out FILE]

Runs against whichever coil is installed. ``--baseline PYTHON`` also times the coil that another
interpreter imports (a virtual environment with an older checkout installed), each of its rates
measured right after this coil's, so that old and new share the machine's state of the moment;
every timed run has a fresh process of its own, this coil's and the baseline's alike.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import coil  # noqa: F401  (registers the environments)
from coil.config import RunConfig, SACConfig, TrainConfig

METHODS = ("coil-forward", "coil-sf", "extrinsic")
WARMUP = SACConfig().warmup_steps


def config(method: str, steps: int, out: Path, device: str = "cpu") -> RunConfig:
    """The defaults, with one evaluation episode at the end only."""
    train = TrainConfig(method=method, steps=steps, eval_every=10**9, eval_episodes=1, threads=1, out=str(out))
    return RunConfig(train=train, sac=SACConfig(device=device))


def train_seconds(method: str, steps: int, device: str) -> float:
    """Seconds of one ``coil.train``: on the CPU the process's own CPU time, which other jobs on the
    machine do not inflate (with one torch thread it is the wall-clock time of a quiet machine);
    on a GPU wall-clock time, since the CPU waits for the device."""
    clock = time.process_time if device == "cpu" else time.perf_counter
    with tempfile.TemporaryDirectory() as tmp:
        start = clock()
        coil.train(config(method, steps, Path(tmp) / "run", device))
        return clock() - start


def pipeline_rate(method: str, steps: int, device: str = "cpu", python: str = sys.executable) -> float:
    """Env steps per second after the warm-up, set-up and evaluation cancelled out; each of the two
    runs in a fresh process of ``python`` (so that one-time costs, imports and first allocations,
    fall on both alike, for this coil and a baseline's)."""

    def seconds(total: int) -> float:
        command = [python, __file__, "--one-time", method, "--steps", str(total), "--device", device]
        return float(subprocess.run(command, check=True, capture_output=True, text=True).stdout.split()[-1])

    return steps / (seconds(WARMUP + 2 * steps) - seconds(WARMUP + steps))


def step_gflop(method: str) -> float:
    """GFLOP of one training step after the warm-up: acting, and ``updates_per_step`` times the
    reward model's update, then SAC's."""
    from torch.utils.flop_counter import FlopCounterMode

    from coil.trainer import Run

    with tempfile.TemporaryDirectory() as tmp:
        run = Run(config(method, WARMUP + 1, Path(tmp) / "run"))
        obs, _ = run.env.reset(seed=0)
        for _ in range(WARMUP):
            obs, done = collect(run, obs, run.env.action_space.sample())
            obs = run.env.reset()[0] if done else obs
        batch = run.buffer.sample(256, run.rng, run.relabel)
        update, act = FlopCounterMode(display=False), FlopCounterMode(display=False)
        with update:
            if run.reward.optimizer is not None:
                run.reward.update(batch)
            run.agent.update(batch, run.reward)
        with act:
            run.agent.act(obs)
        return (run.config.sac.updates_per_step * update.get_total_flops() + act.get_total_flops()) / 1e9


def collect(run, obs, action):
    """One env step into the buffer, through whichever trainer API this coil has."""
    if hasattr(run, "collect"):
        return run.collect(obs, action)
    next_obs, r, terminated, truncated, _ = run.env.step(action)
    run.buffer.add(obs, action, r, next_obs, terminated)
    return next_obs, terminated or truncated


def matmul_gflops(seconds: float = 1.0) -> float:
    a, b = torch.randn(1024, 64), torch.randn(64, 64)
    for _ in range(100):
        a @ b
    n, start = 0, time.process_time()
    while time.process_time() - start < seconds:
        for _ in range(100):
            a @ b
        n += 100
    return n * 2 * 1024 * 64 * 64 / (time.process_time() - start) / 1e9


def sb3_rates(steps: int, seed: int) -> tuple[float, float]:
    """SAC alone in coil and in Stable-Baselines3, Stacking Box with 4 objects, steps/s after 500 random."""
    from stable_baselines3 import SAC as SB3SAC
    from stable_baselines3.common.callbacks import BaseCallback

    from coil.buffer import ReplayBuffer
    from coil.config import BufferConfig, NetConfig
    from coil.sac import SAC

    warmup, env = 500, gym.make("coil/StackingBox-v1", num_objects=4)
    agent = SAC.for_env(env, SACConfig(warmup_steps=warmup), NetConfig(), seed=seed)
    buffer = ReplayBuffer.for_spaces(env.observation_space, env.action_space, BufferConfig(capacity=warmup + steps))
    rng, (obs, _) = np.random.default_rng(seed), env.reset(seed=seed)
    for t in range(warmup + steps):
        if t == warmup:
            start = time.perf_counter()
        action = env.action_space.sample() if t < warmup else agent.act(obs)
        next_obs, reward, term, trunc, _ = env.step(action)
        buffer.add(obs, action, reward, next_obs, term)
        obs = env.reset()[0] if term or trunc else next_obs
        if t >= warmup:
            agent.update(buffer.sample(256, rng))
    coil_rate = steps / (time.perf_counter() - start)

    class Clock(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps == warmup:
                self.start = time.perf_counter()
            return True

    model = SB3SAC("MultiInputPolicy", env, batch_size=256, learning_starts=warmup, train_freq=1, gradient_steps=1, seed=seed, device="cpu")
    clock = Clock()
    model.learn(total_timesteps=warmup + steps, callback=clock)
    return coil_rate, steps / (time.perf_counter() - clock.start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=1000, help="timed steps N per rate")
    parser.add_argument("--rounds", type=int, default=2, help="rates per method (interleaved); the median is reported")
    parser.add_argument("--methods", nargs="+", choices=METHODS, default=list(METHODS), help="the pipelines to time")
    parser.add_argument("--sb3", action="store_true", help="also SAC alone against Stable-Baselines3's")
    parser.add_argument("--baseline", metavar="PYTHON", help="also time the coil of this interpreter, side by side")
    parser.add_argument("--device", default="cpu", choices=("cpu", "cuda"), help="where the networks run (SACConfig.device)")
    parser.add_argument("--one-time", choices=METHODS, help=argparse.SUPPRESS)  # one run's seconds (--steps in all)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "train_speed.json")
    args = parser.parse_args()
    torch.set_num_threads(1)
    if args.one_time:
        print(train_seconds(args.one_time, args.steps, args.device))
        return

    methods = args.methods
    rates, baseline = {m: [] for m in methods}, {m: [] for m in methods}
    peaks = [matmul_gflops()]
    for _ in range(args.rounds):
        for method in methods:
            rates[method].append(pipeline_rate(method, args.steps, args.device))
            if args.baseline:
                baseline[method].append(pipeline_rate(method, args.steps, args.device, python=args.baseline))
        peaks.append(matmul_gflops())
    peak = statistics.median(peaks)
    table = {}
    for method in methods:
        rate, gflop = statistics.median(rates[method]), step_gflop(method)
        table[method] = {"steps_per_second": round(rate, 1), "all_rates": [round(r, 1) for r in rates[method]],
                         "gflop_per_step": round(gflop, 3), "achieved_gflops": round(rate * gflop, 1), "share_of_matmul_peak": round(rate * gflop / peak, 2)}  # fmt: skip
        print(f"{method:<14} {rate:6.1f} steps/s  {gflop:.3f} GFLOP/step  {rate * gflop:5.1f} GFLOP/s  ({rate * gflop / peak:.0%} of the matmul rate)")
        if args.baseline:
            old = statistics.median(baseline[method])
            table[method].update(baseline_steps_per_second=round(old, 1), baseline_all_rates=[round(r, 1) for r in baseline[method]], speedup=round(rate / old, 2))
            print(f"{'':<14} baseline {old:6.1f} steps/s: {rate / old:.2f}x")
    print(f"single-thread matmul 1024x64 @ 64x64: {peak:.1f} GFLOP/s")
    result = {
        "command": f"python benchmarks/train_speed.py --steps {args.steps} --rounds {args.rounds} --device {args.device}" + (f" --methods {' '.join(methods)}" if methods != list(METHODS) else "") + " --sb3" * args.sb3 + (f" --baseline {args.baseline}" if args.baseline else ""),
        "coil": str(Path(coil.__file__).parent),
        "baseline": args.baseline and subprocess.run([args.baseline, "-c", "import coil, pathlib; print(pathlib.Path(coil.__file__).parent)"], capture_output=True, text=True).stdout.strip(),
        "machine": f"{platform.machine()}, {platform.python_implementation()} {platform.python_version()}, torch {torch.__version__}",
        "setting": f"coil/StackingBox-v1, 3 objects, every default, 1 torch thread, networks on {args.device}",
        "device": torch.cuda.get_device_name() if args.device == "cuda" else platform.processor() or platform.machine(),
        "pipelines": table,
        "matmul_gflops": round(peak, 1),
    }
    if args.sb3:
        pairs = [sb3_rates(args.steps, seed) for seed in range(args.rounds)]
        result["sac_vs_sb3"] = {"coil": [round(a, 1) for a, _ in pairs], "sb3": [round(b, 1) for _, b in pairs],
                                "ratio_median": round(statistics.median(a / b for a, b in pairs), 2)}  # fmt: skip
        print(f"SAC alone, StackingBox-4: coil / SB3 = {result['sac_vs_sb3']['ratio_median']:.2f}x")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
