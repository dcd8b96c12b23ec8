"""The training loop of COIL (AAAI-24), "Implementation Details": collect with the goal-conditioned
policy (a new goal (A, B) every episode), then alternately update the reward's model and the
policy (SAC) on the reward's output; evaluate and log.

``train(config)`` (also ``coil.train``) is the Python API; ``coil train`` calls it. Everything a
run keeps between steps (env, agent, buffer, reward, step count) lives in :class:`Run`, which also
writes and reads its directory: ``config.json``, ``metrics.csv``, the checkpoint.
"""

from __future__ import annotations

import csv
import ctypes
import ctypes.util
import dataclasses
import json
import logging
import time
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import coil.envs  # noqa: F401  (registers the environments)
from coil.buffer import ReplayBuffer, object_columns
from coil.config import RunConfig
from coil.rewards import make_reward, oracle_table
from coil.sac import SAC

log = logging.getLogger(__name__)

STORED_REWARDS = ("sparse-gt", "extrinsic")  # rewards kept with the transition, for its own goal (the oracle keeps every goal's)

CHECKPOINT = "checkpoint.pt"
BUFFER = "buffer.pt"  # written with TrainConfig.save_buffer, kept apart: large, and not for git
METRICS = "metrics.csv"
CONFIG = "config.json"
EVAL_BATCH = 50  # evaluation episodes run side by side, the policy acting for all in one pass
EVAL_SEED = 10_000  # evaluation episode k resets with seed EVAL_SEED + k: the same layouts and goals every time
RESUME_SEEDS = 1_000_000  # a resumed run's training env resets with a seed in [1e6, 2e6): see reset_seed
METRIC_COLUMNS = (
    "step", "success_rate", "interaction_fraction", "holding_a_fraction", "return",
    "reward", "alpha", "loss_q", "model_loss", "steps_per_second", "wall_s",
)  # fmt: skip


def make_env(train, num_objects: int | None = None, object_scale: float | None = None) -> gym.Env:
    """The run's environment; coil envs get their number and size of objects."""
    kwargs = {}
    if train.env_id.startswith("coil/"):
        kwargs["num_objects"] = train.num_objects if num_objects is None else num_objects
        kwargs["object_scale"] = train.object_scale if object_scale is None else object_scale
    try:
        return gym.make(train.env_id, **kwargs)
    except gym.error.Error as err:  # an unknown id, a missing dependency
        raise ValueError(f"cannot make the environment {train.env_id!r}: {err}") from None


def eval_envs(train, episodes: int, num_objects: int | None = None, object_scale: float | None = None) -> list[gym.Env]:
    """Copies of the run's env for :func:`evaluate` to run side by side (at most ``EVAL_BATCH``)."""
    return [make_env(train, num_objects, object_scale) for _ in range(max(1, min(episodes, EVAL_BATCH)))]


def evaluate(agent: SAC, env: gym.Env | list[gym.Env], episodes: int, seed: int = EVAL_SEED, deterministic: bool = True) -> dict[str, float]:
    """The deterministic policy (the mean action; ``deterministic=False``: actions sampled from the
    policy) on ``episodes`` episodes with random goals (the same ones every time): an episode
    succeeds if the goal interaction happens at any step. Also the fractions of steps in
    interaction and holding A (the first half of every skill, a sign of progress), and the mean
    episode return of the env's own reward.

    Given a list of copies of the env, as many episodes run side by side, and the policy acts for
    all of them in one forward pass (:meth:`SAC.act_batch`): the same episodes, much faster."""
    if episodes < 1:
        raise ValueError(f"evaluation needs at least one episode, got {episodes}")
    if seed < 0:
        raise ValueError(f"evaluation seeds must be whole numbers of at least 0, got a first seed of {seed}")
    envs = env if isinstance(env, list) else [env]
    successes, in_interaction, holding_a, steps, total_return = 0, 0, 0, 0, 0.0
    for first in range(0, episodes, len(envs)):
        running = {i: e.reset(seed=seed + first + i)[0] for i, e in enumerate(envs[: episodes - first])}  # copy -> its observation
        hit = dict.fromkeys(running, False)
        while running:
            actions = agent.act_batch(list(running.values()), deterministic=deterministic)
            for (i, obs), action in zip(list(running.items()), actions):
                goal_a = int(obs["goal"][0]) if isinstance(obs, dict) else None
                obs, reward, terminated, truncated, info = envs[i].step(action)
                success = bool(info.get("is_success", False))
                hit[i] |= success
                in_interaction += success
                holding_a += goal_a is not None and info.get("held") == goal_a
                total_return += float(reward)
                steps += 1
                running[i] = obs
                if terminated or truncated:
                    del running[i]
        successes += sum(hit.values())
    return {
        "success_rate": successes / episodes,
        "interaction_fraction": in_interaction / max(steps, 1),
        "holding_a_fraction": holding_a / max(steps, 1),
        "return": total_return / episodes,
    }


def keep_freed_memory() -> None:
    """Let glibc's malloc keep freed memory for the next allocation instead of handing it back.

    Every update allocates and frees tensors of a few MB (the K counterfactual states' attention).
    By default glibc returns such blocks to the system at once, and the next update pays for fresh
    pages again: the counterfactual pass ran at half speed (docs/benchmarks.md, "Training speed").
    Nothing changes but where memory comes from; a no-op where the C library has no ``mallopt``."""
    m_trim_threshold, m_mmap_threshold = -1, -3  # from glibc's malloc.h
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c"))
        libc.mallopt(m_mmap_threshold, 64 << 20)  # blocks below 64 MB come from the heap, not mmap
        libc.mallopt(m_trim_threshold, 256 << 20)  # and up to 256 MB of free heap stays in the process
    except (OSError, AttributeError, TypeError):  # not glibc (macOS, Windows, musl without mallopt)
        pass


class Run:
    """Everything that lives through a run and goes into its checkpoint, and its directory."""

    def __init__(self, config: RunConfig):
        self.config = c = config
        self.out = Path(c.train.out)
        torch.set_num_threads(c.train.threads)
        keep_freed_memory()
        self.env = make_env(c.train)
        self.eval_envs = eval_envs(c.train, c.train.eval_episodes)
        self.agent = SAC.for_env(self.env, c.sac, c.net, seed=c.train.seed)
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
        self.reward.to(self.agent.device)
        self.rng = np.random.default_rng(c.train.seed)
        # a stored reward belongs to the episode's goal: only rewards computed from the batch relabel
        stored = c.train.method in STORED_REWARDS or self.agent.kind != "set"
        self.relabel = 0.0 if stored else c.buffer.relabel
        self.step = 0
        self.update_credit = 0.0  # fractional updates owed (updates_per_step may be < 1)
        self.started, self.start_step = time.perf_counter(), 0

    def collect(self, obs, action) -> tuple[dict, bool]:
        """Step the env with ``action`` and store the transition (with every goal's exact reward
        for the oracle); returns the next observation and whether the episode ended."""
        state = self.env.unwrapped.get_state() if self.oracle else None
        next_obs, r, terminated, truncated, _ = self.env.step(action)
        extras = None
        if self.oracle:
            c = self.config
            table = oracle_table(self.scratch_env, self.buffer, state, action, obs, next_obs, c.reward.counterfactuals, self.rng, c.buffer.move_held)
            extras = {"oracle": table}
        self.buffer.add(obs, action, r, next_obs, terminated, extras)
        self.step += 1
        return next_obs, terminated or truncated

    def updates_due(self) -> int:
        """Gradient steps owed after this env step: none during the warm-up (and, after a resume
        without the saved buffer, until the buffer again holds as many transitions as the warm-up
        collects), then ``updates_per_step`` on average."""
        s = self.config.sac
        if self.step <= s.warmup_steps or len(self.buffer) < max(s.batch_size, s.warmup_steps):
            return 0
        self.update_credit += s.updates_per_step
        due = int(self.update_credit)
        self.update_credit -= due
        return due

    def sample(self, for_model: bool = False):
        """A batch for SAC, or for the reward's model (with its share of the largest changes)."""
        changes = self.config.reward.change_batch if for_model else 0.0
        return self.buffer.sample(self.config.sac.batch_size, self.rng, self.relabel, changes)

    def log(self, evaluation: dict, info: dict) -> dict:
        """Append an evaluation to metrics.csv, then write the checkpoint (and the buffer); returns
        the row (losses not yet computed are empty strings)."""
        elapsed = time.perf_counter() - self.started
        row = {
            "step": self.step,
            **evaluation,
            **{k: float(info[k]) if k in info else "" for k in ("reward", "alpha", "loss_q", "model_loss")},
            "steps_per_second": (self.step - self.start_step) / elapsed,
            "wall_s": elapsed,
        }
        with (self.out / METRICS).open("a", newline="") as f:
            csv.writer(f).writerow([f"{row[k]:.6g}" if isinstance(row[k], float) else row[k] for k in METRIC_COLUMNS])
        if self.config.train.save_buffer:  # first: a checkpoint never points past its buffer
            _save(self.buffer_state(), self.out / BUFFER)
        _save(self.state_dict(), self.out / CHECKPOINT)
        return row

    def begin(self) -> None:
        """A new run directory: config.json and the header of metrics.csv (and a fine-tuning start)."""
        if self.out.exists() and not self.out.is_dir():
            raise ValueError(f"{self.out} is a file, not a directory for the run")
        if self.config.train.init_from is not None:
            init_from(self, Path(self.config.train.init_from))
        self.out.mkdir(parents=True, exist_ok=True)
        self._write_records(rows=[])
        self.started = time.perf_counter()

    def resume(self) -> None:
        """Continue from the directory's checkpoint (and buffer); evaluations logged after the
        checkpoint are dropped, to be redone. The new step target goes into config.json."""
        rows = read_metrics_rows(self.out)  # before anything is loaded or written
        self.load_state_dict(load_checkpoint(self.out / CHECKPOINT), self.out / CHECKPOINT)
        log.info("resumed %s at step %d", self.out, self.step)
        if self.config.train.save_buffer and not self.restore_buffer():
            log.warning("%s has no replay buffer of step %d: it refills from the current policy", self.out, self.step)
        self._write_records([row for row in rows if float(row["step"]) <= self.step])
        self.started, self.start_step = time.perf_counter(), self.step

    def _write_records(self, rows: list[dict]) -> None:
        """config.json, and metrics.csv holding ``rows`` (the evaluations kept)."""
        (self.out / CONFIG).write_text(json.dumps(self.config.to_dict(), indent=2) + "\n")
        with (self.out / METRICS).open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=METRIC_COLUMNS, restval="", extrasaction="ignore")
            writer.writeheader()
            writer.writerows(rows)

    def state_dict(self) -> dict:
        return {
            "format": "coil-checkpoint-1",
            "step": self.step,
            "update_credit": self.update_credit,
            "agent": self.agent.state_dict(),
            "reward": self.reward.state_dict(),
            "reward_opt": self.reward.optimizer.state_dict() if self.reward.optimizer else None,
            "rng": self.rng.bit_generator.state,
        }

    def load_state_dict(self, state: dict, source: Path | str = "the checkpoint") -> None:
        with fitting(f"{source} does not fit this run's networks (keys missing or tensors of another shape)"):
            self.agent.load_state_dict(state["agent"])
            self.reward.load_state_dict(state["reward"])
            if state["reward_opt"] is not None:
                self.reward.optimizer.load_state_dict(state["reward_opt"])
            self.rng.bit_generator.state = state["rng"]
            self.step, self.update_credit = int(state["step"]), float(state["update_credit"])

    def buffer_state(self) -> dict:
        """The replay buffer's stored rows (and extras), for ``DIR/buffer.pt``."""
        n, b = len(self.buffer), self.buffer
        arrays = {name: torch.from_numpy(getattr(b, name)[:n].copy()) for name in ReplayBuffer.ARRAYS}
        extras = {name: torch.from_numpy(v[:n].copy()) for name, v in b.extras.items()}
        return {"format": "coil-buffer-1", "step": self.step, "pos": b.pos, "size": n, "arrays": arrays, "extras": extras}

    def restore_buffer(self) -> bool:
        """Load ``DIR/buffer.pt`` if it holds the buffer of the checkpoint's step; whether it did."""
        saved = _load_buffer(self.out / BUFFER)
        if saved is None or int(saved["step"]) != self.step:
            return False
        self.load_buffer_state(saved)
        return True

    def load_buffer_state(self, saved: dict) -> None:
        n, b = int(saved["size"]), self.buffer
        for name in ReplayBuffer.ARRAYS:
            getattr(b, name)[:n] = saved["arrays"][name].numpy()
        for name, v in saved["extras"].items():
            b.extras[name][:n] = v.numpy()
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
    if not all(torch.isfinite(t).all() for _, t in named_tensors(state) if t.is_floating_point()):
        raise ValueError(f"{path} holds weights that are NaN or infinite: the run diverged or the file is corrupt")
    return state


@contextmanager
def fitting(problem: str):
    """Loading a checkpoint into networks it does not fit (keys missing, tensors of another shape)
    raises ``ValueError``: ``problem``, then what torch said."""
    try:
        yield
    except (RuntimeError, KeyError, TypeError, ValueError, AttributeError) as err:
        raise ValueError(f"{problem}: {err}") from None


def named_tensors(tree, prefix: str = ""):
    """(dotted name, tensor) for every tensor in a nested checkpoint."""
    if isinstance(tree, torch.Tensor):
        yield prefix, tree
    elif isinstance(tree, dict):
        for key, value in tree.items():
            yield from named_tensors(value, f"{prefix}.{key}" if prefix else str(key))
    elif isinstance(tree, (list, tuple)):
        for i, value in enumerate(tree):
            yield from named_tensors(value, f"{prefix}.{i}")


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
    agent = SAC.for_env(env, config.sac, config.net, seed=config.train.seed)
    state = load_checkpoint(run_dir / CHECKPOINT)
    with fitting(f"{run_dir / CHECKPOINT} does not fit the networks of {run_dir / CONFIG}"):
        agent.load_state_dict(state["agent"])
    env.close()
    return agent, config, int(state["step"])


def evaluate_run(
    run_dir: Path, episodes: int | None = None, deterministic: bool = True, num_objects: int | None = None, object_scale: float | None = None, first_seed: int | None = None
) -> dict:
    """A run directory's checkpoint evaluated (:func:`evaluate`; ``episodes`` default: the run's
    own ``eval_episodes``), on its env or one with other objects: the record ``coil eval`` prints.
    Episode k resets with seed ``first_seed + k``; the default (``EVAL_SEED``) repeats training's
    own evaluation episodes, and a first seed past them (50,000, say) gives episodes training never saw."""
    first_seed = EVAL_SEED if first_seed is None else first_seed
    agent, config, step = load_agent(Path(run_dir))
    torch.set_num_threads(config.train.threads)
    episodes = config.train.eval_episodes if episodes is None else episodes
    result = evaluate(agent, eval_envs(config.train, episodes, num_objects, object_scale), episodes, seed=first_seed, deterministic=deterministic)
    return {
        "step": step,
        "env": config.train.env_id,
        "num_objects": num_objects or config.train.num_objects,
        "object_scale": object_scale or config.train.object_scale,
        "episodes": episodes,
        "first_seed": first_seed,
        "policy": "deterministic" if deterministic else "stochastic",
        **result,
    }


def load_run(run_dir: Path) -> Run:
    """A run directory's whole run (networks, reward model, normaliser, step) at its checkpoint,
    for analyses; its replay buffer is not loaded (see :meth:`Run.restore_buffer`)."""
    run_dir = Path(run_dir)
    config = read_config(run_dir)  # its out is where it was trained; the run lies in run_dir now (as resuming has it)
    run = Run(dataclasses.replace(config, train=dataclasses.replace(config.train, out=str(run_dir))))
    run.load_state_dict(load_checkpoint(run_dir / CHECKPOINT), run_dir / CHECKPOINT)
    return run


def init_from(run: Run, source: Path) -> None:
    """Load the agent and the reward's model of a pre-trained run into a new one (fine-tuning)."""
    state = load_checkpoint(source / CHECKPOINT)
    with fitting(f"cannot fine-tune from {source}: its networks differ from this run's (same method and network settings needed)"):
        run.agent.load_state_dict(state["agent"])
        run.reward.load_state_dict(state["reward"])
    if state["reward_opt"] is not None and run.reward.optimizer is not None:
        run.reward.optimizer.load_state_dict(state["reward_opt"])
    log.info("initialised from %s (trained for %d steps)", source, state["step"])


def read_metrics_rows(run_dir: Path) -> list[dict[str, str]]:
    """The rows of a run's metrics.csv as written; a missing or garbled file raises ``ValueError``."""
    path = Path(run_dir) / METRICS
    if not path.is_file():
        raise ValueError(f"{path} does not exist: the run directory is incomplete")
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
    header = reader.fieldnames or []
    if "step" not in header or not set(header) <= set(METRIC_COLUMNS):  # runs from before a column was added lack it
        raise ValueError(f"{path} is not a coil metrics file: its header is {header}, the columns are {list(METRIC_COLUMNS)}")
    for i, row in enumerate(rows, start=2):
        try:
            [float(v) for v in row.values() if v != ""]
            float(row["step"])
        except (TypeError, ValueError):
            raise ValueError(f"{path} line {i} is garbled: {row}") from None
    return rows


def read_metrics(run_dir: Path) -> list[dict[str, float]]:
    """The evaluations in a run's metrics.csv, one dict per row (empty cells left out)."""
    return [{k: float(v) for k, v in row.items() if v != ""} for row in read_metrics_rows(run_dir)]


def open_run(config: RunConfig, resume: bool) -> Run:
    """The run of ``config``: new, or with ``resume`` continued from the checkpoint in
    ``config.train.out``, whose config.json must equal ``config`` but for the step target."""
    if not resume:
        run = Run(config)
        run.begin()
        return run
    out = Path(config.train.out)
    saved = read_config(out)
    given = dataclasses.replace(config, train=dataclasses.replace(config.train, steps=saved.train.steps, out=saved.train.out))
    if given != saved:
        raise ValueError(f"{out} holds a run with another config; resuming may change only the number of steps")
    if not (out / CHECKPOINT).exists():
        raise ValueError(f"{out} has no {CHECKPOINT} to resume from")
    run = Run(config)
    run.resume()
    return run


def reset_seed(seed: int, step: int) -> int:
    """The seed of the training env's reset where a run starts (``step`` 0: the run's seed) or
    resumes (one drawn from (seed, step), at or above ``RESUME_SEEDS``): seed + step would replay an
    evaluation episode's layout and goal after a resume at step 10,000 (``EVAL_SEED``) or 50,000
    (the campaigns' fresh episodes, ``coil.sweep.FRESH_SEED``)."""
    if step == 0:
        return seed
    return RESUME_SEEDS + int(np.random.SeedSequence([seed, step]).generate_state(1)[0]) % RESUME_SEEDS


def train(config: RunConfig, resume: bool = False, progress: bool = False, on_evaluation: Callable[[dict], None] | None = None) -> dict:
    """Train one run; returns its final evaluation and where everything was written.

    With ``resume=True`` the run in ``config.train.out`` continues from its checkpoint up to
    ``config.train.steps`` (see :func:`open_run`). ``on_evaluation`` is called with each row of
    metrics.csv once it and the checkpoint are written (``coil sweep`` reports it to Ray Tune)."""
    run = open_run(config, resume)
    c, env, agent, reward = config, run.env, run.agent, run.reward
    bar = progress_bar(c.train.steps, run.step) if progress else None
    start_seed = reset_seed(c.train.seed, run.step)
    obs, _ = env.reset(seed=start_seed)
    env.action_space.seed(start_seed)
    info, evaluation = {}, None
    while run.step < c.train.steps:
        # act, and store the transition
        action = env.action_space.sample() if run.step < c.sac.warmup_steps else agent.act(obs)
        next_obs, episode_over = run.collect(obs, action)
        obs = env.reset()[0] if episode_over else next_obs  # a new goal (A, B) every episode

        # alternately: the reward's model on its own batch, then SAC on the reward of another
        for _ in range(run.updates_due()):
            info_m = reward.update(run.sample(for_model=True)) if reward.optimizer is not None else {}
            info = {**agent.update(run.sample(), reward), **info_m}

        # evaluate the deterministic policy, log, checkpoint
        if run.step % c.train.eval_every == 0 or run.step == c.train.steps:
            evaluation = evaluate(agent, run.eval_envs, c.train.eval_episodes)
            row = run.log(evaluation, info)
            if on_evaluation is not None:
                on_evaluation(row)
            if bar is not None:
                bar.set_postfix(success=f"{evaluation['success_rate']:.2f}", refresh=False)
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    return {"out": str(run.out), "step": run.step, **(evaluation or {})}


def progress_bar(total: int, initial: int):
    """A tqdm bar for a terminal; in a log file or a notebook's stored output (not a TTY), one line
    a minute at most."""
    import sys

    from tqdm import tqdm

    every = 0.1 if sys.stderr.isatty() else 60.0
    return tqdm(total=total, initial=initial, unit="step", dynamic_ncols=True, mininterval=every, maxinterval=max(10.0, every))
