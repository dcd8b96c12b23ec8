"""Diagnostic: what a Stacking Box run's critic and reward make of carrying A onto B.

A (box 0) is put at a distance ``gap`` to the left of B (box 1), the third box in a far corner,
the cursor on A's centre, and A is grabbed; then for the actions toward B (+x at full speed),
hold still, away from B, sideways (+y) and the run's own deterministic action, prints the
critics' Q (min of the twins; with ``SACConfig.model_reward`` the critics' part plus the reward's
model at that action) and the normalised reward the run's model pays for the step's real
outcome. At gap 0.8 one step toward B stacks A on it. 8 layouts per gap. Then the way to A: the
cursor put at a distance from a free A (16 layouts per distance), Q of moving toward A, away,
still, sideways (grab on) and of the policy's action, and the policy's cosine with A - cursor
(within 0.35 in x and y the cursor is over A and grabs it at once). The counterfactual
states come from the run's saved replay buffer, or else from 5,000 steps of its policy. Then, on 20
episodes of the run's deterministic policy: success, how often it holds A, and the mean cosine of
its motion with the direction from A to B while it carries A. Usage::

    python benchmarks/critic_probe.py RUN_DIR
"""

from __future__ import annotations

import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import coil  # noqa: F401
from coil.buffer import Batch
from coil.rewards import pilot_play
from coil.trainer import BUFFER, load_run
from actor_gap import cosine  # benchmarks/ is on the path when run as a script

ACTIONS = {"toward": [1.0, 0.0, 1.0], "still": [0.0, 0.0, 1.0], "away": [-1.0, 0.0, 1.0], "sideways": [0.0, 1.0, 1.0]}
GAPS = (0.8, 1.0, 1.3, 1.8, 2.5)
REACH = (0.0, 0.3, 0.6, 1.0, 1.5, 2.0, 3.0)


def tensors(x) -> torch.Tensor:
    return torch.as_tensor(np.asarray(x), dtype=torch.float32).unsqueeze(0)


def main(run_dir: Path) -> None:
    run = load_run(run_dir)
    agent, reward = run.agent, run.reward
    if (run_dir / BUFFER).exists():
        run.load_buffer_state(torch.load(run_dir / BUFFER, weights_only=True))
    elif hasattr(reward, "buffer"):  # no saved buffer: draw B~ from 5,000 steps of the run's own policy
        reward.buffer = pilot_play(run.env, 5000, seed=1, pilot_fraction=1.0, noise=0.0, oracle_samples=0, policy=agent.act, buffer_config=run.config.buffer)
    env = gym.make("coil/StackingBox-v0", num_objects=3).unwrapped
    print(f"{run_dir}: step {run.step}; Q / reward of the step, mean over 8 layouts")
    print("| gap | " + " | ".join(list(ACTIONS) + ["policy"]) + " | policy's x velocity |")
    print("|---|" + "---|" * (len(ACTIONS) + 2))
    for gap in GAPS:
        cells = {name: [] for name in [*ACTIONS, "policy"]}
        xs = []
        for trial in range(8):
            rng = np.random.default_rng(trial)
            y, xa = rng.uniform(-2, 2), rng.uniform(-2.5, 2.5 - gap)
            corner = np.array([-2.5 if xa > 0 else 2.5, -2.5 if y > 0 else 2.5])
            layout = {"objects": np.array([[xa, y], [xa + gap, y], corner]), "agent": np.array([xa, y])}
            obs, _ = env.reset(seed=trial, options={"goal": (0, 1), "layout": layout})
            obs, *_ = env.step(np.array([0.0, 0.0, 1.0]))  # grab A
            o = agent.obs_to_tensors(obs)
            policy = agent.act(obs, deterministic=True)
            xs.append(policy[0])
            for name, a in [*ACTIONS.items(), ("policy", list(policy))]:
                a_env = torch.tensor([a], dtype=torch.float32)
                state = env.get_state()
                nxt, *_ = env.step(np.asarray(a, dtype=np.float32))
                env.set_state(state)
                batch = Batch(tensors(obs["objects"]), tensors(obs["agent"]), torch.tensor([[0, 1]]), a_env, torch.zeros(1),
                              tensors(nxt["objects"]), tensors(nxt["agent"]), torch.zeros(1), {})
                with torch.no_grad():
                    q = torch.min(*agent.critic(o, agent.to_unit_action(a_env)))
                    if run.config.sac.model_reward:
                        q = q + reward.scaled(reward.raw_state_action(o, a_env))
                    r = reward.scaled(reward.raw(batch))
                cells[name].append((float(q), float(r)))
        row = " | ".join(f"{np.mean([c[0] for c in v]):.2f} / {np.mean([c[1] for c in v]):.2f}" for v in cells.values())
        print(f"| {gap} | {row} | {' '.join(f'{x:+.2f}' for x in xs)} |")
    # the way to A: the cursor put at a distance from a free A (16 layouts per distance)
    print("\n| cursor's distance from A (A free) | Q toward A | away | still | sideways | policy | std of Q(policy) over layouts | policy's cosine with A - cursor |")
    print("|---|---|---|---|---|---|---|---|")
    for d in REACH:
        q, cos = {name: [] for name in ("toward", "away", "still", "sideways", "policy")}, []
        for trial in range(16):
            rng = np.random.default_rng(100 + trial)
            obs, _ = env.reset(seed=100 + trial)
            layout, a = env.layout_from_obs(obs), int(obs["goal"][0])
            for _ in range(50):  # a cursor position inside the arena at that distance
                angle = rng.uniform(0.0, 2.0 * np.pi)
                cursor = layout["objects"][a] + d * np.array([np.cos(angle), np.sin(angle)])
                if np.abs(cursor).max() < env.arena_half - 0.2:
                    break
            obs, _ = env.reset(options={"goal": tuple(int(g) for g in obs["goal"]), "layout": {"objects": layout["objects"], "agent": cursor}})
            o = agent.obs_to_tensors(obs)
            u = layout["objects"][a] - cursor
            u = u / (np.linalg.norm(u) + 1e-9)
            policy = agent.act(obs, deterministic=True)
            cos.append(float(cosine(policy[None, :2], u[None])[0]))
            moves = {"toward": u, "away": -u, "still": 0 * u, "sideways": np.array([-u[1], u[0]])}
            for name, a_env in [*((k, [*v, 1.0]) for k, v in moves.items()), ("policy", list(policy))]:
                with torch.no_grad():
                    q[name].append(float(torch.min(*agent.critic(o, agent.to_unit_action(torch.tensor([a_env], dtype=torch.float32))))))
        print(f"| {d} | " + " | ".join(f"{np.mean(v):.2f}" for v in q.values()) + f" | {np.std(q['policy']):.2f} | {np.mean(cos):+.2f} |")
    # and in the run's own episodes (20, random layouts and goals, deterministic policy)
    data = pilot_play(run.env, 2000, seed=7, pilot_fraction=1.0, noise=0.0, oracle_samples=0, policy=lambda o: agent.act(o, deterministic=True))
    n = len(data)
    rows, goal = np.arange(n), data.goal[:n].astype(np.int64)
    a, b = data.objects[rows, goal[:, 0]], data.objects[rows, goal[:, 1]]
    carrying = (a[:, 5] > 0.5) & (a[:, 2] < 0.5)  # A held and not on a box
    to_b, move = b[:, :2] - a[:, :2], data.action[:n, :2]
    toward_b = cosine(move, to_b)
    print(f"own episodes: success {(data.reward[:n].reshape(-1, 100) > 0).any(1).mean():.2f}, holds A in {(a[:, 5] > 0.5).mean():.2f} of steps, "
          f"mean cosine of the cursor's motion with B - A while carrying A: {toward_b[carrying].mean():+.2f}")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
