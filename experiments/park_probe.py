"""Diagnostic (issue 30): where a Stacking Box policy parks beside A, is it the critic or the actor
that keeps the cursor out of reach?

Most failed episodes of a trained policy never pick A up: the deterministic policy parks, stuck or
dithering, 0.45-0.9 from A's centre (0.45 is the reach of the cursor's disc). This plays the
run's deterministic policy on the campaign report's fresh episodes (``coil.sweep.FRESH_SEED`` on,
as ``failures.py --fresh``) and, in each episode that ends so (A never picked up, the cursor
holding nothing), probes its last state s, the park point:

- **the simulator**, from a snapshot of s: *step in* (full speed straight at A's centre, grab on,
  until A is held, at most ``STEP_IN`` steps) and then the deterministic policy, against the
  policy alone and the sampled policy alone (the mean of ``SAMPLES`` tries) from s, each for
  ``HORIZON`` steps: does A land on B?
- **the critic** (its two heads combined as SAC combines them, ``coil.sac.twin_mean``): Q(s, a)
  for the policy's own mean action and for the step-in action, and, at the state s_k where the
  step-in first holds A (after k steps), gamma^k Q(s_k, pi(s_k)), the value of having stepped in
  that a Bellman-consistent critic gives Q(s, step in) at least roughly (the exact reward pays
  almost nothing for reaching A).

As a control, the same critic's action gap, (Q(s, step in) - Q(s, stand still)) / |Q(s, policy)|,
at the park points and at the approach states of the successful episodes (the first state in
which the cursor, holding nothing, is outside A's reach but within ``BAND`` of A's centre).

If the simulator says stepping in works but the critic ranks it below parking, the critic is wrong
at the reach's edge; if the critic ranks stepping in higher and the actor still parks, the actor
does not follow its critic. Usage (records go to ``experiments/results/park_probe/``)::

    python experiments/park_probe.py RUN_DIR [RUN_DIR ...] [--episodes 200]
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

import numpy as np
import torch

from coil.sac import twin_mean
from coil.sweep import FRESH_EPISODES, FRESH_SEED
from coil.trainer import load_agent, make_env
from failures import classify

OUT = Path(__file__).resolve().parent / "results" / "park_probe"
STEP_IN, HORIZON, SAMPLES = 25, 50, 4
DEVIATION, DEVIATION_SAMPLES = (1, 2, 3), 8  # steps of a short step-in, tries of the sampled policy after it
PARKED = "A never picked up, cursor ends holding nothing"
BAND = 0.9  # approach states: the cursor, holding nothing, beyond reach but within this of A's centre


def approach_state(agent, env, seed: int) -> dict | None:
    """The first state of the deterministic policy's episode ``seed`` in which the cursor, holding
    nothing, is farther from A's centre than its reach (half side plus grab radius) but within
    ``BAND`` of it, both in Chebyshev distance (so out of reach, the env's rule being the Euclidean
    gap to the footprint), or None."""
    obs, _ = env.reset(seed=seed)
    a, reach = int(obs["goal"][0]), env.unwrapped.half + env.unwrapped.grab_radius
    for _ in range(HORIZON):
        to_a = float(np.abs(obs["objects"][a, :2] - obs["agent"][:2]).max())
        if obs["agent"][2] < 0.5 and reach < to_a <= BAND:
            return obs
        obs, *_ = env.step(agent.act(obs, deterministic=True))
    return None


def action_gaps(agent, obs: dict) -> dict:
    """Q(s, a) of the policy's mean action, of stepping in and of standing still (the policy's grab)."""
    a, policy = int(obs["goal"][0]), agent.act(obs, deterministic=True)
    stay = np.array([0.0, 0.0, policy[2]], dtype=np.float32)
    return {"q_policy": q_value(agent, obs, policy), "q_in": q_value(agent, obs, step_in_action(obs, a)), "q_stay": q_value(agent, obs, stay)}


def q_value(agent, obs: dict, action: np.ndarray) -> float:
    """The critic's Q(s, a), a in env units."""
    with torch.no_grad():
        q1, q2 = agent.critic(agent.obs_to_tensors([obs]), agent.to_unit_action(torch.as_tensor(action[None], dtype=torch.float32, device=agent.device)))
    return float(twin_mean(q1, q2)[0])


def step_in_action(obs: dict, a: int) -> np.ndarray:
    to_a = obs["objects"][a, :2] - obs["agent"][:2]
    return np.array([*(to_a / max(np.linalg.norm(to_a), 1e-9)), 1.0], dtype=np.float32)


def rollout(agent, env, state: dict, seed: int, plan: str, step_in: int = STEP_IN) -> tuple[bool, dict | None]:
    """From the snapshot ``state``: ``plan`` is "policy", "sampled", "step in" (then the policy) or
    "step in, then sampled"; a step-in lasts until A is held, at most ``step_in`` steps. Returns
    whether A rested on B within ``HORIZON`` steps and, for a step-in, the observation and step at
    which A was first held (None if never)."""
    env.reset(seed=seed)  # the episode's own goal and a fresh step count
    env.unwrapped.set_state(state)
    obs = env.unwrapped._observation()
    a = int(obs["goal"][0])
    grabbed = None
    for t in range(HORIZON):
        if plan.startswith("step in") and grabbed is None and t < step_in:
            action = step_in_action(obs, a)
        else:
            action = agent.act(obs, deterministic=plan in ("policy", "step in"))
        obs, _, terminated, truncated, info = env.step(action)
        if plan.startswith("step in") and grabbed is None and info["held"] == a:
            grabbed = {"obs": obs, "steps": t + 1}
        if info["is_success"]:
            return True, grabbed
        if terminated or truncated:
            break
    return False, grabbed


def success_rate(agent, env, state: dict, seed: int, plan: str, tries: int, step_in: int = STEP_IN) -> float:
    """The mean success of ``tries`` rollouts of ``plan`` from the snapshot (for the sampled policy)."""
    return sum(rollout(agent, env, state, seed, plan, step_in)[0] for _ in range(tries)) / tries


def deviations(agent, env, state: dict, seed: int) -> dict:
    """Success from a park point after stepping in for only k steps (k in ``DEVIATION``), then the
    deterministic policy, and then the sampled policy (the mean of ``DEVIATION_SAMPLES`` tries):
    what a k-step deviation from the policy is worth in the simulator."""
    row = {}
    for k in DEVIATION:
        row[f"in_{k}_policy"] = rollout(agent, env, state, seed, "step in", step_in=k)[0]
        row[f"in_{k}_sampled"] = success_rate(agent, env, state, seed, "step in, then sampled", DEVIATION_SAMPLES, step_in=k)
    return row


def probe(run_dir: Path, episodes: int) -> dict:
    torch.set_num_threads(1)
    agent, config, step = load_agent(run_dir)
    env, play = make_env(config.train), make_env(config.train)
    gamma, parks, approaches, states = agent.config.gamma, [], [], []
    for k in range(episodes):
        seed = FRESH_SEED + k
        episode = classify(agent, play, seed)
        if episode["kind"] == "success" and (obs := approach_state(agent, play, seed)) is not None:
            approaches.append({"seed": seed, **action_gaps(agent, obs)})
        if episode["kind"] != PARKED:
            continue
        state, obs = play.unwrapped.get_state(), play.unwrapped._observation()  # the park point
        gaps = action_gaps(agent, obs)
        row = {"seed": seed, "to_a": episode["to_a"], "q_park": gaps["q_policy"], "q_in": gaps["q_in"], "q_stay": gaps["q_stay"]}
        row["policy"] = rollout(agent, env, state, seed, "policy")[0]
        row["sampled"] = success_rate(agent, env, state, seed, "sampled", SAMPLES)
        row["step_in"], grabbed = rollout(agent, env, state, seed, "step in")
        if grabbed is not None:
            held = grabbed["obs"]
            row["grab_steps"] = grabbed["steps"]
            row["value_after_grab"] = gamma ** grabbed["steps"] * q_value(agent, held, agent.act(held, deterministic=True))
        parks.append(row)
        states.append(state)
    for row, state in zip(parks, states):  # after the others, so that their sampled tries draw as before
        row.update(deviations(agent, env, state, row["seed"]))
    mean = lambda key: round(statistics.mean(r[key] for r in parks if key in r), 3) if any(key in r for r in parks) else None  # noqa: E731
    grabbed = [r for r in parks if "value_after_grab" in r]
    return {
        "run": str(run_dir), "step": step, "episodes": episodes, "first_seed": FRESH_SEED, "parked": len(parks),
        "simulator": {"policy": sum(r["policy"] for r in parks), "sampled": round(sum(r["sampled"] for r in parks), 2), "step_in": sum(r["step_in"] for r in parks),
                      "step_in_holds_a": len(grabbed), "median_steps_to_hold": float(np.median([r["grab_steps"] for r in grabbed])) if grabbed else None},
        "critic": {"q_park": mean("q_park"), "q_in": mean("q_in"), "in_above_park": sum(r["q_in"] > r["q_park"] for r in parks),
                   "value_after_grab": mean("value_after_grab"), "in_below_value_after_grab": sum(r["q_in"] < r["value_after_grab"] for r in grabbed),
                   "park_below_value_after_grab": sum(r["q_park"] < r["value_after_grab"] for r in grabbed)},
        "deviation": {f"step_in_{k}": {"policy": sum(r[f"in_{k}_policy"] for r in parks), "sampled": round(sum(r[f"in_{k}_sampled"] for r in parks), 2)} for k in DEVIATION},
        "gap_in_minus_stay": {"parks": relative_gap(parks, "q_park"), "approaches": relative_gap(approaches, "q_policy"), "approach_states": len(approaches)},
        "parks": parks,
        "approaches": approaches,
    }  # fmt: skip


def relative_gap(rows: list[dict], reference: str) -> float | None:
    """The median of (Q step in - Q stand still) / |Q of the policy's action|: the critic's action gap."""
    return round(float(np.median([(r["q_in"] - r["q_stay"]) / max(abs(r[reference]), 1e-6) for r in rows])), 4) if rows else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--episodes", type=int, default=FRESH_EPISODES)
    args = parser.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    print("| run | parked | simulator from the park: policy / sampled / step in, then policy | step in holds A (median steps) | critic: Q park / Q step in / gamma^k V after the grab | Q step in > Q park | Q step in < gamma^k V | Q park < gamma^k V | (Q step in - Q stand still) / Q: parks, approaches of successes (states) | step in for 1 / 2 / 3 steps, then policy; then sampled |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for run in args.runs:
        result = probe(run, args.episodes)
        (OUT / f"{run.parent.name}-{run.name}.json").write_text(json.dumps(result, indent=1) + "\n")
        s, c, g, n = result["simulator"], result["critic"], result["gap_in_minus_stay"], result["parked"]
        print(f"| {run.name} | {n} of {args.episodes} | {s['policy']} / {s['sampled']} / {s['step_in']} | {s['step_in_holds_a']} ({s['median_steps_to_hold']}) | "
              f"{c['q_park']} / {c['q_in']} / {c['value_after_grab']} | {c['in_above_park']} | {c['in_below_value_after_grab']} | {c['park_below_value_after_grab']} | "
              f"{g['parks']}, {g['approaches']} ({g['approach_states']}) | "
              f"{' / '.join(str(d['policy']) for d in result['deviation'].values())}; {' / '.join(str(d['sampled']) for d in result['deviation'].values())} |", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
