"""The training loop of COIL (AAAI-24), "Implementation Details": collect with the goal-conditioned
policy (a new goal (A, B) every episode), then alternately update the reward's model and the
policy (SAC) on the sampled batch; evaluate, log, checkpoint and resume.

``train(config)`` (also ``coil.train``) is the Python API; ``coil train`` calls it.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import logging
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import coil.envs  # noqa: F401  (registers the environments)
from coil.buffer import ReplayBuffer, object_columns
from coil.config import RunConfig, TrainConfig
from coil.rewards import make_reward, oracle_table
from coil.sac import SAC, colored_noise

log = logging.getLogger(__name__)

STORED_REWARDS = ("sparse-gt", "extrinsic")  # rewards kept with the transition, for its own goal (the oracle keeps every goal's)

CHECKPOINT = "checkpoint.pt"
BUFFER = "buffer.pt"  # written with TrainConfig.save_buffer, kept apart: large, and not for git
METRICS = "metrics.csv"
CONFIG = "config.json"
EVAL_SEED = 10_000  # evaluation episode k resets with seed EVAL_SEED + k: the same layouts and goals every time
METRIC_COLUMNS = ("step", "success_rate", "interaction_fraction", "holding_a_fraction", "reward", "alpha", "loss_q", "model_loss", "steps_per_second", "wall_s")


def make_env(train, num_objects: int | None = None, object_scale: float | None = None) -> gym.Env:
    """The run's environment; coil envs get their number and size of objects."""
    kwargs = {}
    n = train.num_objects if num_objects is None else num_objects
    scale = train.object_scale if object_scale is None else object_scale
    if train.env_id == "coil/StackingBox-v0":
        kwargs = {"num_objects": n, "object_size": scale}
    elif train.env_id == "coil/MagneticBlocks-v0":
        kwargs = {"num_objects": n, "object_scale": scale}
    return gym.make(train.env_id, **kwargs)


def evaluate(agent: SAC, env: gym.Env, episodes: int, seed: int = EVAL_SEED, deterministic: bool = True) -> dict[str, float]:
    """The deterministic policy (the mean action; ``deterministic=False``: actions sampled from the
    policy) on ``episodes`` episodes with random goals (the same ones every time): an episode
    succeeds if the goal interaction happens at any step. Also the fractions of steps in
    interaction and holding A (the first half of every skill, a sign of progress)."""
    successes, in_interaction, holding_a, steps = 0, 0, 0, 0
    for k in range(episodes):
        obs, info = env.reset(seed=seed + k)
        done, hit = False, False
        while not done:
            goal_a = int(obs["goal"][0]) if isinstance(obs, dict) else None
            obs, _, terminated, truncated, info = env.step(agent.act(obs, deterministic=deterministic))
            success = bool(info.get("is_success", False))
            hit |= success
            in_interaction += success
            holding_a += goal_a is not None and info.get("held") == goal_a
            steps += 1
            done = terminated or truncated
        successes += hit
    return {
        "success_rate": successes / episodes,
        "interaction_fraction": in_interaction / max(steps, 1),
        "holding_a_fraction": holding_a / max(steps, 1),
    }


class Run:
    """Everything that lives through a run and goes into its checkpoint."""

    def __init__(self, config: RunConfig):
        self.config = c = config
        torch.set_num_threads(c.train.threads)
        self.env = make_env(c.train)
        self.eval_env = make_env(c.train)
        self.agent = SAC(self.env.observation_space, self.env.action_space, c.sac, c.net, seed=c.train.seed)
        self.oracle = c.train.method == "oracle"
        extras = None
        if self.oracle:
            if not hasattr(self.env.unwrapped, "intervene"):
                raise ValueError(f"the oracle replays interventions through the env's get_state/intervene/set_state (coil's envs); {c.train.env_id!r} has none")
            n = self.env.observation_space["objects"].shape[0]
            extras = {"oracle": ((n, n), np.float32)}  # every goal's exact reward
        self.buffer = ReplayBuffer.for_spaces(
            self.env.observation_space, self.env.action_space, c.buffer, extras=extras, device=c.sac.device, object_columns=object_columns(self.env)
        )
        self.scratch_env = make_env(c.train) if self.oracle else None  # replays interventions
        self.reward = make_reward(c.train.method, self.agent.dims, self.agent.action_dim, self.buffer, self.agent.policy, c.net, c.reward, c.train.seed)
        if c.buffer.priority > 0 and c.sac.n_step > 1:
            raise ValueError("BufferConfig.priority (prioritised replay) works with 1-step returns only (SACConfig.n_step=1)")
        if c.train.start_near > 0 and not hasattr(self.env.unwrapped, "layout_from_obs"):
            raise ValueError(f"TrainConfig.start_near needs an env with reset layouts (coil's envs); {c.train.env_id!r} has none")
        if c.sac.model_reward and not self.reward.of_state_action:
            raise ValueError(
                f"SACConfig.model_reward needs a reward that is a function of (s, a); {c.train.method!r} is not "
                "(use coil-sf, or coil-forward with RewardConfig.forward_target 'predicted')"
            )
        self.reward.to(self.agent.device)
        self.rng = np.random.default_rng(c.train.seed)
        # a stored reward belongs to the episode's goal: only rewards computed from the batch relabel
        stored = c.train.method in STORED_REWARDS or self.agent.kind != "set"
        self.relabel = 0.0 if stored else c.buffer.relabel
        self.step = 0
        self.update_credit = 0.0  # fractional updates owed (updates_per_step may be < 1)

    def state_dict(self) -> dict:
        state = {
            "format": "coil-checkpoint-1",
            "step": self.step,
            "update_credit": self.update_credit,
            "agent": self.agent.state_dict(),
            "reward": self.reward.state_dict(),
            "reward_opt": self.reward.optimizer.state_dict() if self.reward.optimizer else None,
            "rng": self.rng.bit_generator.state,
        }
        return state

    def load_state_dict(self, state: dict) -> None:
        self.step = int(state["step"])
        self.update_credit = float(state["update_credit"])
        self.agent.load_state_dict(state["agent"])
        self.reward.load_state_dict(state["reward"])
        if state["reward_opt"] is not None:
            self.reward.optimizer.load_state_dict(state["reward_opt"])
        self.rng.bit_generator.state = state["rng"]

    def buffer_state(self) -> dict:
        """The replay buffer's stored rows (and extras), for ``DIR/buffer.pt``."""
        n, b = len(self.buffer), self.buffer
        arrays = {name: torch.from_numpy(getattr(b, name)[:n].copy()) for name in ReplayBuffer.ARRAYS}
        extras = {name: torch.from_numpy(v[:n].copy()) for name, v in b.extras.items()}
        state = {"format": "coil-buffer-1", "step": self.step, "pos": b.pos, "size": n, "arrays": arrays, "extras": extras}
        if b.priorities is not None:
            state["priorities"] = torch.from_numpy(b.priorities[:n].copy())
            state["max_priority"] = b.max_priority
        return state

    def load_buffer_state(self, saved: dict) -> None:
        n, b = int(saved["size"]), self.buffer
        for name in ReplayBuffer.ARRAYS:
            getattr(b, name)[:n] = saved["arrays"][name].numpy()
        for name, v in saved["extras"].items():
            b.extras[name][:n] = v.numpy()
        if b.priorities is not None:  # a buffer saved without priorities starts them all equal
            b.priorities[:n] = saved["priorities"].numpy() if "priorities" in saved else 1.0
            b.max_priority = float(saved.get("max_priority", 1.0))
        b.pos, b.size = int(saved["pos"]), n


def _save(state: dict, path: Path) -> None:
    torch.save(state, path.with_name(path.name + ".tmp"))
    path.with_name(path.name + ".tmp").replace(path)  # never a half-written file


def load_checkpoint(path: Path) -> dict:
    """A checkpoint written by :func:`train`, loaded without unpickling arbitrary objects."""
    if not Path(path).exists():
        raise ValueError(f"{path} does not exist: the run has no checkpoint yet")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # truncated, corrupted, or not a torch file at all
        raise ValueError(f"{path} is not a readable coil checkpoint ({type(err).__name__}: {err})") from err
    if not isinstance(state, dict) or state.get("format") != "coil-checkpoint-1":
        raise ValueError(f"{path} is a torch file but not a coil checkpoint")
    return state


def _load_buffer(path: Path) -> dict | None:
    """A saved replay buffer, or None if there is none or it cannot be read."""
    if not path.exists():
        return None
    try:
        saved = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # truncated or foreign: resume without it rather than fail
        log.warning("ignoring %s: not a readable buffer (%s)", path, err)
        return None
    return saved if isinstance(saved, dict) and saved.get("format") == "coil-buffer-1" else None


def read_config(run_dir: Path) -> RunConfig:
    path = Path(run_dir) / CONFIG
    if not path.exists():
        raise ValueError(f"{run_dir} has no {CONFIG}: it is not a coil run directory")
    return RunConfig.from_dict(json.loads(path.read_text()))


def load_agent(run_dir: Path) -> tuple[SAC, RunConfig, int]:
    """The trained policy of a run directory: the agent with its checkpoint's weights, the run's
    config and the step the checkpoint was written at."""
    run_dir = Path(run_dir)
    config = read_config(run_dir)
    env = make_env(config.train)
    agent = SAC(env.observation_space, env.action_space, config.sac, config.net, seed=config.train.seed)
    state = load_checkpoint(run_dir / CHECKPOINT)
    agent.load_state_dict(state["agent"])
    env.close()
    return agent, config, int(state["step"])


def load_run(run_dir: Path) -> Run:
    """A run directory's whole run (networks, reward model, normaliser, step) at its checkpoint,
    for analyses; its replay buffer is not loaded (see :meth:`Run.load_buffer_state`)."""
    run_dir = Path(run_dir)
    run = Run(read_config(run_dir))
    run.load_state_dict(load_checkpoint(run_dir / CHECKPOINT))
    return run


def init_from(run: Run, source: Path) -> None:
    """Load the agent and the reward's model of a pre-trained run into a new one (fine-tuning)."""
    state = load_checkpoint(source / CHECKPOINT)
    try:
        run.agent.load_state_dict(state["agent"])
        run.reward.load_state_dict(state["reward"])
    except (RuntimeError, KeyError) as err:
        raise ValueError(
            f"cannot fine-tune from {source}: its networks differ from this run's (same method and network settings needed): {err}"
        ) from err
    if state["reward_opt"] is not None and run.reward.optimizer is not None:
        run.reward.optimizer.load_state_dict(state["reward_opt"])
    log.info("initialised from %s (trained for %d steps)", source, state["step"])


def read_metrics(run_dir: Path) -> list[dict[str, float]]:
    """The evaluations in a run's metrics.csv, one dict per row (empty cells left out)."""
    with (Path(run_dir) / METRICS).open() as f:
        return [{k: float(v) for k, v in row.items() if v != ""} for row in csv.DictReader(f)]


def reset_near(env, rng: np.random.Generator, distance: float, tries: int = 20) -> dict:
    """Reset ``env`` (a coil env) with a new goal (A, B) and layout, then move A to a random point
    at most ``distance`` from B (centre to centre) where the env's layout rules allow it (the
    first of ``tries`` draws that does; else the plain layout). Returns the first observation."""
    obs, _ = env.reset()
    layout = env.unwrapped.layout_from_obs(obs)
    a, b = (int(g) for g in obs["goal"])
    for _ in range(tries):
        angle, r = rng.uniform(0.0, 2.0 * np.pi), distance * np.sqrt(rng.uniform())  # uniform over the disc
        objects = layout["objects"].copy()
        objects[a, :2] = objects[b, :2] + r * np.array([np.cos(angle), np.sin(angle)])
        try:
            return env.reset(options={"goal": (a, b), "layout": {"objects": objects, "agent": layout["agent"]}})[0]
        except ValueError:  # overlapping another object or out of the arena: draw again
            continue
    return obs


def near_distance(config: TrainConfig, env, step: int) -> float:
    """The largest distance of A from B for a near start at ``step``: ``start_near_distance``,
    grown linearly over ``start_near_grow`` steps to the diagonal of the env's arena."""
    if config.start_near_grow <= 0:
        return config.start_near_distance
    diagonal = 2.0 * np.sqrt(2.0) * env.unwrapped.arena_half
    grown = min(1.0, step / config.start_near_grow)
    return float(config.start_near_distance + grown * max(0.0, diagonal - config.start_near_distance))


def train(config: RunConfig, resume: bool = False, progress: bool = False) -> dict:
    """Train one run; returns its final evaluation and where everything was written.

    With ``resume=True`` the run in ``config.train.out`` continues from its checkpoint (its
    config.json wins over ``config``)."""
    out = Path(config.train.out)
    if resume:  # the directory's own config.json, wherever the directory has been moved to
        config = read_config(out)
        config = dataclasses.replace(config, train=dataclasses.replace(config.train, out=str(out)))
    out.mkdir(parents=True, exist_ok=True)
    run = Run(config)
    c = config
    if resume and (out / CHECKPOINT).exists():
        run.load_state_dict(load_checkpoint(out / CHECKPOINT))
        log.info("resumed %s at step %d", out, run.step)
        saved = _load_buffer(out / BUFFER) if c.train.save_buffer else None
        if saved is not None and int(saved["step"]) == run.step:
            run.load_buffer_state(saved)
        elif c.train.save_buffer:
            log.warning("%s has no replay buffer of step %d: it refills from the current policy", out, run.step)
        with (out / METRICS).open() as f:
            rows = list(csv.DictReader(f))
        kept = [r for r in rows if float(r["step"]) <= run.step]  # rows after the checkpoint are redone
        if kept != rows or (rows and tuple(rows[0]) != METRIC_COLUMNS):  # (an older coil wrote fewer columns)
            with (out / METRICS).open("w", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=METRIC_COLUMNS, restval="", extrasaction="ignore")
                writer.writeheader()
                writer.writerows(kept)
    else:
        if c.train.init_from is not None:
            init_from(run, Path(c.train.init_from))
        (out / CONFIG).write_text(json.dumps(config.to_dict(), indent=2) + "\n")
        with (out / METRICS).open("w", newline="") as f:
            csv.writer(f).writerow(METRIC_COLUMNS)

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=c.train.steps, initial=run.step, unit="step", dynamic_ncols=True)
    env, agent, buffer, reward = run.env, run.agent, run.buffer, run.reward
    obs, _ = env.reset(seed=c.train.seed + run.step)
    env.action_space.seed(c.train.seed + run.step)
    start, start_step, info_u, last_eval = time.perf_counter(), run.step, {}, None
    horizon = (env.spec.max_episode_steps if env.spec is not None else None) or 1000
    noise, t = None, 0  # coloured exploration noise: one sequence per episode, t its step
    greedy = False  # this episode acts with the policy's mean (SACConfig.mean_episodes)
    while run.step < c.train.steps:
        if c.sac.noise_color > 0 and (noise is None or t >= len(noise)):
            noise, t = colored_noise(c.sac.noise_color, agent.action_dim, horizon, run.rng), 0
        if run.step < c.sac.warmup_steps:
            action = env.action_space.sample()
        else:
            action = agent.act(obs, deterministic=greedy, noise=None if noise is None else noise[t])
        t += 1
        state = env.unwrapped.get_state() if run.oracle else None
        next_obs, r, terminated, truncated, _ = env.step(action)
        extras = None
        if run.oracle:
            extras = {"oracle": oracle_table(run.scratch_env, buffer, state, action, obs, next_obs, c.reward.counterfactuals, run.rng, c.buffer.move_held, run.reward.columns)}
        buffer.add(obs, action, r, next_obs, terminated, extras)
        if terminated or truncated:  # a new goal (and noise sequence) every episode
            near = c.train.start_near > 0 and run.rng.random() < c.train.start_near
            obs, noise = (reset_near(env, run.rng, near_distance(c.train, env, run.step)) if near else env.reset()[0]), None
            greedy = c.sac.mean_episodes > 0 and run.rng.random() < c.sac.mean_episodes
        else:
            obs = next_obs
        run.step += 1

        # learning starts after the warm-up, and (after a resume without the saved buffer) once the
        # buffer again holds as many transitions as the warm-up collects
        if run.step > c.sac.warmup_steps and len(buffer) >= max(c.sac.batch_size, c.sac.warmup_steps):
            run.update_credit += c.sac.updates_per_step
            while run.update_credit >= 1.0:
                # the reward's model, then the policy on its reward. The model learns from the data as it is
                # (the policy's uniform batch, or the first steps of its sequences), from its own uniform batch
                # where the critics' batch is prioritised, or from its own change-rich batch
                own = c.buffer.priority > 0 or c.reward.change_batch > 0
                if own:
                    info_m = reward.update(buffer.sample(c.sac.batch_size, run.rng, run.relabel, c.reward.change_batch, c.reward.change_quantile))
                if c.buffer.priority > 0:
                    batch, rows, weights = buffer.sample_prioritized(c.sac.batch_size, run.rng, run.relabel)
                    info_u = {**agent.update(batch, reward, weights=weights), **info_m}
                    buffer.update_priorities(rows, info_u["td_error"])
                elif c.sac.n_step == 1:
                    batch = buffer.sample(c.sac.batch_size, run.rng, run.relabel)
                    info_m = info_m if own else reward.update(batch)
                    info_u = {**agent.update(batch, reward), **info_m}
                else:  # n steps of each sequence
                    batch, valid = buffer.sample_sequences(c.sac.batch_size, c.sac.n_step, run.rng, run.relabel)
                    info_m = info_m if own else reward.update(batch.rows(slice(0, c.sac.batch_size)))
                    info_u = {**agent.update(batch, reward, valid), **info_m}
                run.update_credit -= 1.0

        if run.step % c.train.eval_every == 0 or run.step == c.train.steps:
            last_eval = evaluate(agent, run.eval_env, c.train.eval_episodes)
            elapsed = time.perf_counter() - start
            row = {
                "step": run.step,
                **last_eval,
                **{k: float(info_u[k]) if k in info_u else "" for k in ("reward", "alpha", "loss_q", "model_loss")},
                "steps_per_second": (run.step - start_step) / elapsed,
                "wall_s": elapsed,
            }
            with (out / METRICS).open("a", newline="") as f:
                csv.writer(f).writerow([f"{row[k]:.6g}" if isinstance(row[k], float) else row[k] for k in METRIC_COLUMNS])
            if c.train.save_buffer:  # first: a checkpoint never points past its buffer
                _save(run.buffer_state(), out / BUFFER)
            _save(run.state_dict(), out / CHECKPOINT)
            if bar is not None:
                bar.set_postfix(success=f"{last_eval['success_rate']:.2f}", refresh=False)
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    return {"out": str(out), "step": run.step, **(last_eval or {})}
