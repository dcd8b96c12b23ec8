"""Exact replay of Magnetic Blocks (issue 28): restoring a snapshot taken at any step of mixed play
(the scripted pilot with action noise, or uniformly random actions) and stepping the same actions
repeats the original's observations, one step ahead and to the end of the episode."""

import gymnasium as gym
import numpy as np

from coil.envs.pilots import pilot_for

CONFIGS = ((4, 1.0), (8, 1.0), (4, 0.33), (8, 0.66))
TOL = 1e-5


def _diff(o1, o2):
    return max(float(np.max(np.abs(o1[k].astype(np.float64) - o2[k].astype(np.float64)))) for k in ("objects", "agent"))


def _same_info(i1, i2):
    return i1["held"] == i2["held"] and i1["is_success"] == i2["is_success"] and np.array_equal(i1["connected"], i2["connected"])


def replay_mismatches(episodes: int, steps: int = 150) -> dict[str, int]:
    """Counts over ``episodes`` of mixed play: one-step checks (restore + one step, from every
    snapshot) and replays (restore + the rest of the episode, from 2 snapshots), with how many
    differed by more than TOL, and how many snapshots held a block or had a magnet weld."""
    one_step_bad, replay_bad, one_step_checks, replays, held_steps, welded_steps = 0, 0, 0, 0, 0, 0
    for ep in range(episodes):
        n, scale = CONFIGS[ep % len(CONFIGS)]
        rng = np.random.default_rng([28, ep])
        random_play, noise = ep % 3 == 2, (0.1, 0.3, 0.6)[(ep // 3) % 3]
        env = gym.make("coil/MagneticBlocks-v0", num_objects=n, object_scale=scale).unwrapped
        copy = gym.make("coil/MagneticBlocks-v0", num_objects=n, object_scale=scale).unwrapped
        copy.reset(seed=10_000 + ep)  # another episode, overwritten by every set_state
        pilot = pilot_for(env)
        obs, _ = env.reset(seed=ep)
        states, actions, future = [], [], []
        for _ in range(steps):
            states.append(env.get_state())
            a = rng.uniform(-1, 1, 4) if random_play else pilot(obs) + rng.normal(0.0, noise, 4)
            obs, _, _, _, info = env.step(a)
            actions.append(a)
            future.append((obs, info))
        for t in range(steps):  # restore + one step, from every snapshot
            copy.set_state(states[t])
            o, _, _, _, inf = copy.step(actions[t])
            one_step_checks += 1
            held_steps += states[t]["held"] >= 0
            welded_steps += any(j[0] != n for j in states[t]["joints"])
            one_step_bad += _diff(o, future[t][0]) > TOL or not _same_info(inf, future[t][1])
        for t in rng.choice(steps - 1, size=2, replace=False):  # restore + the rest of the episode
            copy.set_state(states[t])
            replays += 1
            for k in range(t, steps):
                o, _, _, _, inf = copy.step(actions[k])
                if _diff(o, future[k][0]) > TOL or not _same_info(inf, future[k][1]):
                    replay_bad += 1
                    break
    return {"episodes": episodes, "one_step_checks": one_step_checks, "one_step_mismatches": one_step_bad, "replays": replays,
            "replay_mismatches": replay_bad, "snapshots_holding": held_steps, "snapshots_welded": welded_steps}  # fmt: skip


def test_magnetic_blocks_replay_is_exact_in_mixed_play():
    counts = replay_mismatches(48)
    # the fuzz exercised grabs and magnet welds, where replay used to split
    assert counts["snapshots_holding"] > 0.1 * counts["one_step_checks"] and counts["snapshots_welded"] > 0.02 * counts["one_step_checks"]
    assert (counts["one_step_mismatches"], counts["replay_mismatches"]) == (0, 0), counts
