"""Diagnostic for the Stacking Box shortfall (issue 30): does the policy reach and grab A precisely?

The simulator oracle (the exact counterfactual reward, so nothing here depends on a learned reward)
is trained on Stacking Box with 2 boxes that start side by side (their footprints 0.05 to 0.5
apart along one axis), so that an episode is mostly "fly to A and grab it" and a run shows the
parking of the 3-object campaign in minutes: 15,000 steps take about 2 minutes on one core. For each run it
reports, from its final checkpoint:

- the success rate on 200 fresh episodes (first seed 50,000: layouts training never evaluated on),
  with the mean action and with sampled actions;
- how the deterministic policy's failures fail: episodes that never pick A up, by the cursor's
  distance from A's footprint at the end (within the env's grab reach: 0.1 for v1, on the
  footprint for v0; beside A, up to 0.5; farther), and how many of
  those within reach had the grab output off for their last 20 steps (sitting on A, not grabbing);
  of all failures, those that moved B (grabbed it, or put it on A) and those that end at a wall;
- the critic's aim: the cursor is put down, holding nothing, at 8 random offsets from A in each of
  40 fresh layouts (none within 0.1 of A's footprint, where grabbing, not the direction, matters); the angle between the direction to A and (a) the actor's mean velocity,
  (b) the best of 16 full-speed directions by the critics' Q (their mean, as SAC combines them;
  the minimum before 2026-12-21; grab as the actor has it), per
  band of distance from A's centre. 0 degrees is a policy that heads straight for A. Also the
  angle between the best directions of the two critic heads alone: how much of the aim is noise,
  and how the actor's and the critic's directions lean toward B (``critic_aim``).

Its records made before 2026-12-24 (every tag but ``holding-heads``) have one head per network,
coil's default until then (``"holding_heads": false`` in their config.json): the oracle of today's
networks is ``holding-heads``; ``--set net.holding_heads=false`` trains the older ones.

A hypothesis is a ``--set SECTION.FIELD=VALUE`` of the run's config (``sac.updates_per_step=1``,
``net.hidden=128``); ``--env v0`` trains on the point grab of ``coil/StackingBox-v0``. Runs are
resumable and a finished one is only re-read; each run's record is
``experiments/results/grab_diagnostic/TAG/ENV-sSEED/`` (metrics.csv, config.json, result.json).
Start two processes on two cores, one seed each::

    python experiments/grab_diagnostic.py --env v1 v0 --seeds 0 1 [--steps 15000] [--set FIELD=V ...] [--tag NAME]
    python experiments/grab_diagnostic.py --table [--tag NAME]   # the means of every finished run
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

import numpy as np
import torch
from gymnasium.envs.registration import register

from coil.config import RunConfig, TrainConfig
from coil.envs import stacking_box as sb
from coil.sac import twin_mean
from coil.trainer import CHECKPOINT, evaluate, eval_envs, load_agent, make_env, train

OUT = Path(__file__).resolve().parent / "results" / "grab_diagnostic"
FRESH_SEED, EPISODES, AIM_LAYOUTS, AIM_OFFSETS = 50_000, 200, 40, 8
PAIR_GAP = (sb.LAYOUT_MARGIN, 0.5)  # how far apart the two footprints start
BANDS = ((0.35, 0.6), (0.6, 0.85), (0.85, 1.5), (1.5, 3.0))  # cursor to A's centre, world units
NEAR = 0.5  # the failure classes' distance from A's footprint beyond grab reach
AIM_CLEARANCE = sb.AGENT_RADIUS  # critic_aim probes no closer to A's footprint than this


def side_by_side(env_class):
    """``env_class`` whose random layout puts the two boxes next to each other."""

    class SideBySide(env_class):
        def _random_layout(self, rng: np.random.Generator) -> np.ndarray:
            side, lim = 2.0 * self.half, sb.ARENA_HALF - self.half - sb.LAYOUT_MARGIN
            first = rng.uniform(-lim, lim, size=2)
            while True:
                gap = side + rng.uniform(*PAIR_GAP)  # the Chebyshev distance between the centres
                edge = rng.uniform(-gap, gap)
                second = first + rng.permutation([gap * rng.choice([-1, 1]), edge])  # on a random side of the first
                if np.all(np.abs(second) <= lim):
                    return np.array([first, second])

    SideBySide.__name__ = f"SideBySide{env_class.__name__}"
    return SideBySide


ENVS = {"v1": "coil/StackingBoxPair-v1", "v0": "coil/StackingBoxPair-v0"}
for version, env_class in (("v1", sb.StackingBoxEnv), ("v0", sb.StackingBoxV0Env)):
    register(id=ENVS[version], entry_point=side_by_side(env_class), max_episode_steps=100, kwargs={"num_objects": 2, "object_scale": 1.0})


def run_config(version: str, seed: int, steps: int, overrides: list[str], out: Path) -> RunConfig:
    config = RunConfig(train=TrainConfig(env_id=ENVS[version], method="oracle", num_objects=2, steps=steps, seed=seed, eval_every=2_500, out=str(out)))
    return with_overrides(config, overrides)


def with_overrides(config: RunConfig, overrides: list[str]) -> RunConfig:
    """``config`` with each ``SECTION.FIELD=VALUE`` of ``overrides`` set (``--set``)."""
    sections = config.to_dict()
    for item in overrides:
        key, _, value = item.partition("=")
        section, _, name = key.partition(".")
        if section not in sections or name not in sections[section]:
            raise SystemExit(f"--set {item}: no config field {key!r}")
        try:
            sections[section][name] = json.loads(value)  # numbers, true / false, null
        except json.JSONDecodeError:
            sections[section][name] = value  # a choice such as gaussian
    return RunConfig.from_dict(sections)


def failures(agent, env, episodes: int) -> dict:
    """How the deterministic policy's failed episodes fail: those that never pick A up, by where
    the cursor ends; and, over all failures, those that moved B (grabbed it, or put it on A: the
    goal reversed) and those that end at a wall."""
    ends = dict.fromkeys(("within reach", "beside", "farther", "within reach, grab off for 20 steps", "failed", "moved B", "at a wall"), 0)
    for k in range(episodes):
        obs, _ = env.reset(seed=FRESH_SEED + k)
        a, b = (int(g) for g in obs["goal"])
        picked = moved_b = success = False
        grabs, done = [], False
        while not done:
            action = agent.act(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            picked |= info["held"] == a or int(info["support"][a]) >= 0
            moved_b |= info["held"] == b or int(info["support"][b]) == a
            success |= info["is_success"]
            grabs.append(action[2])
            done = terminated or truncated
        if success:
            continue
        ends["failed"] += 1
        ends["moved B"] += int(moved_b)
        ends["at a wall"] += int(np.abs(obs["agent"][:2]).max() > sb.ARENA_HALF - 0.15)
        if picked:
            continue
        gap = float(sb.footprint_gap(obs["agent"][:2] - obs["objects"][a, :2], env.unwrapped.half))
        where = "within reach" if gap <= env.unwrapped.grab_radius + 1e-6 else "beside" if gap <= NEAR else "farther"
        ends[where] += 1
        ends["within reach, grab off for 20 steps"] += int(where == "within reach" and max(grabs[-20:]) <= 0.0)
    return ends


def angle(u: np.ndarray, v: np.ndarray) -> float:
    cos = float(u @ v / max(np.linalg.norm(u) * np.linalg.norm(v), 1e-9))
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


@torch.no_grad()
def critic_aim(agent, env, rng: np.random.Generator) -> dict:
    """Mean angle (degrees) off the direction to A of the actor's velocity and of the critic's best
    full-speed direction, per band of distance from A, with the cursor holding nothing; and how
    each leans toward B: the mean of cos(its direction, A to B) - cos(direction to A, A to B), 0
    for an aim straight at A, positive for one pulled toward B's side."""
    agent.critic.eval()  # normalisation layers, where a probe has them, use their running statistics
    directions = np.stack([np.cos(np.linspace(0, 2 * np.pi, 16, endpoint=False)), np.sin(np.linspace(0, 2 * np.pi, 16, endpoint=False))], 1)
    errors = {band: ([], [], [], [], []) for band in BANDS}
    lim = sb.ARENA_HALF - sb.AGENT_RADIUS
    unit = lambda v: v / max(np.linalg.norm(v), 1e-9)  # noqa: E731
    for k in range(AIM_LAYOUTS):
        obs, _ = env.reset(seed=FRESH_SEED + EPISODES + k)
        goal, xy = obs["goal"], obs["objects"][:, :2].astype(np.float64)
        a, b = int(goal[0]), int(goal[1])
        to_b = (xy[b] - xy[a]) / np.linalg.norm(xy[b] - xy[a])
        for _ in range(AIM_OFFSETS):
            band = BANDS[rng.integers(len(BANDS))]
            offset = rng.uniform(*band) * np.array([np.cos(t := rng.uniform(0, 2 * np.pi)), np.sin(t)])
            if np.any(np.abs(xy[a] + offset) > lim) or sb.footprint_gap(offset, env.unwrapped.half) <= AIM_CLEARANCE:
                continue
            obs, _ = env.reset(seed=0, options={"goal": goal, "layout": {"objects": xy, "agent": xy[a] + offset}})
            to_a = -offset
            action = agent.act(obs, deterministic=True)
            tensors = agent.obs_to_tensors([obs] * len(directions))
            candidates = torch.as_tensor(np.column_stack([directions, np.full(len(directions), action[2])]), dtype=torch.float32, device=agent.device)
            q1, q2 = agent.critic(tensors, agent.to_unit_action(candidates))
            best = directions[int(twin_mean(q1, q2).argmax())]
            errors[band][0].append(angle(action[:2], to_a))
            errors[band][1].append(angle(best, to_a))
            errors[band][2].append(angle(directions[int(q1.argmax())], directions[int(q2.argmax())]))
            errors[band][3].append(float((unit(action[:2]) - unit(to_a)) @ to_b))
            errors[band][4].append(float((best - unit(to_a)) @ to_b))
    return {
        f"{lo}-{hi}": {"actor": round(statistics.mean(e[0]), 1), "critic": round(statistics.mean(e[1]), 1), "heads": round(statistics.mean(e[2]), 1),
                       "actor_lean": round(statistics.mean(e[3]), 3), "critic_lean": round(statistics.mean(e[4]), 3), "probes": len(e[0])}  # fmt: skip
        for (lo, hi), e in errors.items()
        if e[0]
    }


def diagnose(run_dir: Path) -> dict:
    torch.set_num_threads(1)
    agent, config, step = load_agent(run_dir)
    envs = eval_envs(config.train, EPISODES)
    result = {"step": step, "episodes": EPISODES, "first_seed": FRESH_SEED}
    for name, deterministic in (("deterministic", True), ("sampled", False)):
        result[name] = evaluate(agent, envs, EPISODES, seed=FRESH_SEED, deterministic=deterministic)["success_rate"]
    env = make_env(config.train)
    result["failures"] = failures(agent, env, EPISODES)
    result["critic_aim"] = critic_aim(agent, env, np.random.default_rng(0))
    return result


def diagnosed_run(config: RunConfig, out: Path) -> dict:
    """Train ``config`` into ``out`` (resumable) unless its ``result.json`` exists, then write and
    return that record (:func:`diagnose`)."""
    if not (out / "result.json").exists():
        train(config, resume=(out / CHECKPOINT).exists())
        (out / "result.json").write_text(json.dumps(diagnose(out), indent=2) + "\n")
    return json.loads((out / "result.json").read_text())


def table(tag: str) -> str:
    groups: dict[str, list[dict]] = {}
    for path in sorted((OUT / tag).glob("*/result.json")):
        groups.setdefault(path.parent.name.rsplit("-s", 1)[0], []).append(json.loads(path.read_text()))
    lines = [
        f"{tag}: env | seeds | deterministic | sampled | never picked up A, ending: within reach / beside (to 0.5) / farther | "
        "failures that moved B / ended at a wall | aim of actor / critic / head 1 against head 2, by band (deg)"
    ]
    for env, results in groups.items():
        mean = lambda key: statistics.mean(r[key] for r in results)  # noqa: E731
        fails = {k: sum(r["failures"][k] for r in results) for k in results[0]["failures"]}
        bands = results[0]["critic_aim"].keys()
        aim = ", ".join(f"{b}: " + "/".join(f"{statistics.mean(r['critic_aim'][b][k] for r in results):.0f}" for k in ("actor", "critic", "heads")) for b in bands)
        per_seed = " ".join(f"{r['deterministic']:.3f}" for r in results)
        lines.append(
            f"{env} | {len(results)} | {mean('deterministic'):.3f} ({per_seed}) | {mean('sampled'):.3f} | "
            f"{fails['within reach']} / {fails['beside']} / {fails['farther']} ({fails['within reach, grab off for 20 steps']} with grab off) | "
            f"{fails['moved B']} / {fails['at a wall']} of {fails['failed']} | {aim}"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", nargs="+", choices=sorted(ENVS), default=["v1"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--steps", type=int, default=15_000)
    parser.add_argument("--set", dest="overrides", nargs="*", default=[], metavar="SECTION.FIELD=VALUE")
    parser.add_argument("--tag", default="baseline", help="the record's folder under experiments/results/grab_diagnostic/")
    parser.add_argument("--table", action="store_true", help="only print the table of the finished runs")
    args = parser.parse_args()
    if not args.table:
        for version in args.env:
            for seed in args.seeds:
                out = OUT / args.tag / f"{version}-s{seed}"
                print(out.name, diagnosed_run(run_config(version, seed, args.steps, args.overrides, out), out), flush=True)
    print(table(args.tag))


if __name__ == "__main__":
    main()
