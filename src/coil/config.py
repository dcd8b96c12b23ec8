"""Every setting of coil's learning core, as frozen dataclasses validated at construction.

Each field carries its help text and allowed range in its metadata, so that the checks here and
the command line are generated from one description. Defaults follow the paper's "Implementation
Details" (set attention over objects, SAC) where it gives them, and measured facts where it does
not (docs/results.md, "The defaults and why").
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

METHODS = ("coil-forward", "coil-sf", "sparse-gt", "forward-curiosity", "sid", "rnd", "oracle", "extrinsic")
"""The rewards a run can optimise (see ``coil.rewards``)."""


def param(default: Any, help: str, low: float | None = None, high: float | None = None, choices=None, integer=False):
    """A dataclass field with its help text and allowed values (checked by :func:`validate`)."""
    return field(default=default, metadata={"help": help, "low": low, "high": high, "choices": choices, "integer": integer})


def validate(config) -> None:
    """Raise ``ValueError`` naming the first field whose value is outside its allowed values."""
    for f in dataclasses.fields(config):
        value, meta = getattr(config, f.name), f.metadata
        name = f"{type(config).__name__}.{f.name}"
        if meta.get("choices") is not None:
            if value not in meta["choices"]:
                raise ValueError(f"{name} must be one of {list(meta['choices'])}, got {value!r}")
            continue
        if value is None or (meta.get("low") is None and meta.get("high") is None):
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{name} must be a number, got {value!r}")
        if meta.get("integer") and not float(value).is_integer():
            raise ValueError(f"{name} must be an integer, got {value!r}")
        low = -math.inf if meta["low"] is None else meta["low"]
        high = math.inf if meta["high"] is None else meta["high"]
        if not (low <= value <= high):
            raise ValueError(f"{name} must be in [{low}, {high}], got {value!r}")


@dataclass(frozen=True)
class NetConfig:
    """The networks of Figure 2: set attention over objects, or plain MLPs for Box observations."""

    hidden: int = param(64, "width of every hidden layer and of the attention embedding", 8, 4096, integer=True)
    heads: int = param(4, "attention heads (must divide hidden)", 1, 64, integer=True)
    attention_layers: int = param(1, "attention blocks of the goal queries over the objects", 1, 8, integer=True)
    mlp_layers: int = param(2, "hidden layers of each head (and of the plain MLPs)", 1, 8, integer=True)
    egocentric: bool = param(True, "also give every object token its x, y relative to the agent's", choices=(True, False))
    holding_heads: bool = param(True, "the actor and each critic get a head for while the agent holds an object and one for while it does not (envs whose agent has a holding flag)", choices=(True, False))

    def __post_init__(self):
        validate(self)
        if self.hidden % self.heads:
            raise ValueError(f"NetConfig.heads must divide NetConfig.hidden, got hidden={self.hidden}, heads={self.heads}")


@dataclass(frozen=True)
class SACConfig:
    """Soft Actor-Critic (Haarnoja et al. 2018) with twin critics and automatic entropy tuning."""

    gamma: float = param(0.95, "discount factor", 0.0, 0.9999)
    tau: float = param(0.005, "Polyak averaging rate of the target critics", 0.0, 1.0)
    lr_actor: float = param(3e-4, "learning rate of the actor", 1e-7, 1.0)
    lr_critic: float = param(3e-4, "learning rate of the critics", 1e-7, 1.0)
    lr_alpha: float = param(3e-4, "learning rate of the entropy temperature", 1e-7, 1.0)
    init_alpha: float = param(0.1, "initial entropy temperature", 1e-6, 100.0)
    target_entropy: float | None = param(None, "entropy target; None means -(action dimensions)", -1000.0, 1000.0)
    batch_size: int = param(256, "transitions per gradient step", 1, 65536, integer=True)
    updates_per_step: float = param(0.5, "gradient steps per environment step (update-to-data ratio)", 0.0, 64.0)
    warmup_steps: int = param(1000, "environment steps of uniformly random actions before learning", 0, 10**9, integer=True)
    device: str = param("cpu", "torch device for the networks", choices=("cpu", "cuda"))

    def __post_init__(self):
        validate(self)


@dataclass(frozen=True)
class BufferConfig:
    """The replay buffer, the counterfactual intervention on object B, and hindsight goals."""

    capacity: int = param(1_000_000, "transitions kept (oldest overwritten first)", 1, 10**9, integer=True)
    intervention: str = param(
        "buffer",
        "how a counterfactual o_B is drawn: a random object row of a random stored transition, or o_B plus noise",
        choices=("buffer", "gaussian"),
    )
    noise_std: float = param(0.5, "standard deviation of the 'gaussian' intervention", 0.0, 100.0)
    move_held: bool = param(False, "also move a B the agent holds or grabs at this step (the paper's plain sampling)", choices=(True, False))
    settle: bool = param(True, "objects resting on a moved B drop with it gone, as in the simulator (envs with a 'z' column)", choices=(True, False))
    relabel: float = param(0.5, "fraction of each batch given a new goal: the hindsight one where the episode has it (A the object held now or next, B where A is let go), else a random one", 0.0, 1.0)

    def __post_init__(self):
        validate(self)


@dataclass(frozen=True)
class RewardConfig:
    """The intrinsic reward's own model and the normalisation of what SAC sees."""

    counterfactuals: int = param(4, "counterfactual samples o_B~ per transition (K), averaged", 1, 64, integer=True)
    lr: float = param(3e-4, "learning rate of the reward's model (forward model, successor features, RND)", 1e-7, 1.0)
    change_batch: float = param(
        0.25, "fraction of the reward model's batch drawn from the stored transitions with the largest object changes", 0.0, 1.0
    )
    sf_gamma: float = param(0.5, "discount of the successor features (eq. 4; the paper gives none)", 0.0, 0.9999)
    tau: float = param(0.005, "Polyak rate of the successor features' target network", 0.0, 1.0)
    normalize: bool = param(True, "divide intrinsic rewards by their running root-mean-square", choices=(True, False))
    norm_momentum: float = param(0.01, "update rate of that running estimate", 0.0, 1.0)

    def __post_init__(self):
        validate(self)


@dataclass(frozen=True)
class TrainConfig:
    """One training run: which env and method, how long, how it is evaluated and saved."""

    env_id: str = param("coil/StackingBox-v1", "Gymnasium id of the environment")
    method: str = param("coil-forward", "the reward SAC optimises", choices=METHODS)
    num_objects: int | None = param(3, "objects in a coil env (None for other envs)", 2, 8, integer=True)
    object_scale: float = param(1.0, "size of the objects relative to the default (coil envs)", 0.25, 1.5)
    steps: int = param(20_000, "environment steps in all (a resumed run continues up to it)", 1, 10**9, integer=True)
    seed: int = param(0, "seed of the env, the networks and the sampling", 0, 2**31 - 1, integer=True)
    eval_every: int = param(2_500, "environment steps between evaluations (and checkpoints)", 1, 10**9, integer=True)
    eval_episodes: int = param(50, "episodes per evaluation, deterministic policy, random goals", 1, 10**6, integer=True)
    save_buffer: bool = param(False, "also save the replay buffer (DIR/buffer.pt, large) with every checkpoint", choices=(True, False))
    threads: int = param(1, "torch threads (one per process is fastest on a 2-core machine)", 1, 256, integer=True)
    out: str = param("runs/latest", "directory for config.json, metrics.csv, checkpoints and the plot")
    init_from: str | None = param(None, "fine-tune: start from the networks and reward model of this run directory's checkpoint")

    def __post_init__(self):
        validate(self)


@dataclass(frozen=True)
class RunConfig:
    """Everything a run needs; written to ``DIR/config.json``."""

    train: TrainConfig = field(default_factory=TrainConfig)
    sac: SACConfig = field(default_factory=SACConfig)
    net: NetConfig = field(default_factory=NetConfig)
    buffer: BufferConfig = field(default_factory=BufferConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> RunConfig:
        unknown = set(d) - set(SECTIONS)
        if unknown:
            raise ValueError(f"unknown config sections {sorted(unknown)}; allowed: {sorted(SECTIONS)}")
        sections = {}
        for k, v in d.items():
            allowed = {f.name for f in dataclasses.fields(SECTIONS[k])}
            if set(v) - allowed:
                raise ValueError(f"unknown fields {sorted(set(v) - allowed)} in config section {k!r}; allowed: {sorted(allowed)}")
            sections[k] = SECTIONS[k](**v)
        return cls(**sections)


SECTIONS = {"train": TrainConfig, "sac": SACConfig, "net": NetConfig, "buffer": BufferConfig, "reward": RewardConfig}
"""The sections of a ``RunConfig`` (and of ``config.json``), by name."""
