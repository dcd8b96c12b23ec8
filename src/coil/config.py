"""Every setting of coil's learning core, as frozen dataclasses validated at construction.

Each field carries its help text and allowed range in its metadata, so that the checks here and
the command line are generated from one description. Defaults follow the paper's "Implementation
Details" (set attention over objects, SAC) where it gives them, and measured facts where it does not:
discount 0.95 for 100-step episodes, and 64-wide layers, because on a 2-core CPU the width sets the
training speed (benchmarks/train_speed.py) and the objects' states have fewer than 10 numbers.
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
    return field(
        default=default,
        metadata={"help": help, "low": low, "high": high, "choices": choices, "integer": integer},
    )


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

    encoder: str = param(
        "attention",
        "how networks read the objects: 'attention' (Figure 2, any number of objects) or 'ordered' (the rows of A, B, "
        "then the others by index, concatenated for the MLP heads: fixed N, a baseline architecture)",
        choices=("attention", "ordered"),
    )
    hidden: int = param(64, "width of every hidden layer and of the attention embedding", 8, 4096, integer=True)
    heads: int = param(4, "attention heads (must divide hidden)", 1, 64, integer=True)
    attention_layers: int = param(1, "attention blocks of the goal queries over the objects", 1, 8, integer=True)
    mlp_layers: int = param(2, "hidden layers of each head (and of the plain MLPs)", 1, 8, integer=True)
    actor_encoder: str = param(
        "shared",
        "'shared': the actor reads the critics' set encoder, detached (one encoding per state); 'own': the actor has "
        "its own encoder, trained by the policy loss",
        choices=("shared", "own"),
    )
    egocentric: bool = param(
        True, "also give every object token its x, y relative to the agent's (columns 0-1 of both)", choices=(True, False)
    )
    goal_relative: bool = param(
        False,
        "also give every object token its x, y relative to A's and to B's (columns 0-1): the attention's keys and "
        "values are computed per token, so without them whether an object lies next to A (where a carried A would "
        "land on it) is only in the mixed sum the attention returns. Measured on Stacking Box (3 objects): no gain, "
        "neither in the forward model's error at stackings nor in success",
        choices=(True, False),
    )

    fourier_octaves: int = param(
        0,
        "K > 0 also gives every object token sin and cos of its relative x, y columns (the egocentric and "
        "goal-relative ones) at wavelengths 8, 4, ..., 8 / 2^(K-1) observation units (Fourier features, Tancik et al. "
        "2020): a ReLU network fits sharp changes over a few tenths of a unit, such as the edge of a box's footprint "
        "where a grab starts to work, only slowly from the raw coordinates. Measured on Stacking Box (oracle reward, boxes "
        "1.5x, K = 4): no gain, slower early learning",
        0,
        12,
        integer=True,
    )

    def __post_init__(self):
        validate(self)
        if self.hidden % self.heads:
            raise ValueError(f"NetConfig.heads must divide NetConfig.hidden, got hidden={self.hidden}, heads={self.heads}")
        if self.fourier_octaves and not (self.egocentric or self.goal_relative):
            raise ValueError("NetConfig.fourier_octaves needs relative columns to encode: egocentric or goal_relative")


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
    n_step: int = param(
        1,
        "steps of the critics' return before bootstrapping (n-step returns: a reward reaches the states n steps "
        "before it in one update; each update computes n times the rewards)",
        1,
        64,
        integer=True,
    )
    model_reward: bool = param(
        False,
        "the critics learn Q(s, a) - r(s, a) and the reward is added from the reward's own model at each action "
        "(one-step model-based value expansion): the actor then follows the model's own gradient of the reward, so a "
        "rare, sharp interaction (a stacking) is not left to the critics to learn from its few samples; for rewards "
        "that are a function of (s, a): COIL-SF, COIL-Forward with forward_target 'predicted'; 1-step returns only",
        choices=(True, False),
    )
    mean_q_weight: float = param(
        0.0,
        "weight w of a deterministic policy gradient term -w * Q(s, tanh(mu)) in the actor's loss: SAC's loss puts "
        "the policy's mean where Q averaged over the policy's spread is highest, which is not the critics' best action "
        "when that spread is wide; evaluation acts with the mean, so this term pulls the mean onto the critics' best",
        0.0,
        100.0,
    )
    target_action: str = param(
        "sampled",
        "the next action the critics' target bootstraps from: 'sampled' (SAC: a' ~ pi, with its entropy bonus, so Q "
        "is the sampled policy's value) or 'mean' (a' = tanh(mu), no entropy term, as TD3's target without its "
        "smoothing noise: Q is the value of the mean policy that evaluation acts with, so a state where that policy "
        "stands still or cycles, which a sampled policy leaves by chance, is worth only its own reward). Measured on "
        "Stacking Box (oracle reward, boxes 1.5x): the mean and sampled policies then score alike, both at the "
        "defaults' mean policy's level",
        choices=("sampled", "mean"),
    )
    updates_per_step: float = param(1.0, "gradient steps per environment step (update-to-data ratio)", 0.0, 64.0)
    warmup_steps: int = param(1000, "environment steps of uniformly random actions before learning", 0, 10**9, integer=True)
    noise_color: float = param(
        0.0,
        "exponent beta of the exploration noise's power spectrum 1/f^beta while collecting: 0 is SAC's white noise, "
        "1 pink noise (Eberhard et al. 2023), 2 red; coloured noise is drawn per episode and keeps the policy's "
        "per-step variance, so moves and grabs persist over several steps",
        0.0,
        3.0,
    )
    mean_episodes: float = param(
        0.0,
        "fraction of training episodes (after the warm-up) acted with the policy's mean, the action evaluation "
        "takes, instead of samples: their transitions show the critics the fixed points and small cycles that only "
        "the deterministic policy falls into",
        0.0,
        1.0,
    )
    device: str = param("cpu", "torch device for the networks", choices=("cpu", "cuda"))

    def __post_init__(self):
        validate(self)
        if self.model_reward and self.n_step > 1:
            raise ValueError("SACConfig.model_reward works with 1-step returns only (n_step=1)")


@dataclass(frozen=True)
class BufferConfig:
    """The replay buffer and the counterfactual intervention on object B."""

    capacity: int = param(1_000_000, "transitions kept (oldest overwritten first)", 1, 10**9, integer=True)
    intervention: str = param(
        "buffer",
        "how a counterfactual o_B is drawn: 'buffer' (a random object row of a random stored transition) "
        "or 'gaussian' (o_B plus noise)",
        choices=("buffer", "gaussian"),
    )
    draw_from: str = param(
        "any",
        "whose states the 'buffer' intervention draws: 'any' object row of a random stored transition, or 'b', the row "
        "of that transition's B (so A's own states, where a policy keeps holding A, are not drawn as B's)",
        choices=("any", "b"),
    )
    noise_std: float = param(0.5, "standard deviation of the 'gaussian' intervention", 0.0, 100.0)
    noise_on: str = param(
        "all",
        "which columns of o_B the 'gaussian' intervention perturbs: 'all' (o_B plus noise, as the paper says) or "
        "'position' (x and y only: B moved a little, its level, velocity and the rest kept; envs with x, y columns)",
        choices=("all", "position"),
    )
    min_distance: float = param(
        0.0,
        "draw counterfactual B states at least this far (x, y, world units) from A, so that 'B elsewhere' cannot stage "
        "an interaction of its own (a B placed in A's path); 0 draws anywhere, as the paper does",
        0.0,
        100.0,
    )
    distance_metric: str = param(
        "euclidean",
        "how min_distance is measured: 'euclidean', or 'chebyshev' (the larger of |dx|, |dy|: with min_distance the "
        "side of a square object, a counterfactual B never overlaps A, an impossible state whose simulated outcome "
        "in Stacking Box is A stacked on B, paid to any step that holds A)",
        choices=("euclidean", "chebyshev"),
    )
    move_held: bool = param(
        False,
        "also move a B the agent holds or grabs at this step (the paper's plain sampling); by default such a B keeps "
        "its state, since moving it frees the agent's grip (or leaves it to A), which rewards holding B over A",
        choices=(True, False),
    )
    settle: bool = param(
        True,
        "objects resting on a moved B drop with it gone (by B's level + 1) and B lands on the floor, as in the "
        "simulator's intervention (envs with a 'z' column); false leaves them floating where B was",
        choices=(True, False),
    )
    priority: float = param(
        0.0,
        "exponent alpha of prioritised replay (Schaul et al. 2016): transitions are drawn with probability "
        "proportional to (|TD error| + 0.001)^alpha (new ones at the highest priority so far), so that rare, "
        "well-paid steps (a stacking) are replayed until the critics have learned them; 0 draws uniformly",
        0.0,
        1.0,
    )
    priority_correction: float = param(
        0.4, "exponent beta of prioritised replay's importance weights (N P(i))^-beta on the critics' loss (1 corrects fully)", 0.0, 1.0
    )
    relabel: float = param(
        0.5,
        "fraction of each sampled batch whose goal (A, B) is replaced by a random pair (A by relabel_next_held's rule "
        "where it applies), so every transition teaches every goal; applies to rewards computed from the batch and to "
        "the oracle's, stored for every goal (not to sparse-gt or extrinsic, stored for the episode's goal); 0 keeps every stored goal",
        0.0,
        1.0,
    )
    relabel_held: bool = param(
        False,
        "a relabelled transition in which an object is held gets that object as A (and a random other as B), so "
        "carrying X onto Y by accident teaches the goal (X, Y) (envs with a 'held' column)",
        choices=(True, False),
    )
    relabel_next_held: bool = param(
        True,
        "a relabelled transition gets as A the object the cursor holds in it or, if none, the next one it holds in "
        "the same episode (hindsight's 'future' goals, ReplayBuffer.hindsight), so every approach to a box teaches "
        "the way to it as A; rows with no later grab keep a random A (envs with a 'held' column; takes precedence "
        "over relabel_held)",
        choices=(True, False),
    )
    relabel_partner: bool = param(
        True,
        "with relabel_next_held, B is the object nearest to that A (x, y, z) when the cursor next lets A go in the "
        "episode (a stacking puts A on it), so every carry teaches the way to B too; otherwise a random other",
        choices=(True, False),
    )

    def __post_init__(self):
        validate(self)


@dataclass(frozen=True)
class RewardConfig:
    """The intrinsic reward's own model and the normalisation of what SAC sees."""

    counterfactuals: int = param(4, "counterfactual samples o_B~ per transition (K), averaged", 1, 64, integer=True)
    forward_target: str = param(
        "observed",
        "what COIL-Forward compares the counterfactual prediction f(s~, a) with: 'observed', A's actual next state "
        "(eq. 1 as the paper writes it; the reward then also holds the model's own error, which pays whatever it "
        "predicts badly, as curiosity does), or 'predicted', the model's factual prediction f(s, a) (the form of "
        "COIL-SF's eq. 5: only the change the model attributes to B)",
        choices=("observed", "predicted"),
    )
    columns: str = param(
        "all",
        "the columns of A's state the rewards compare, comma-separated env column names (e.g. 'x,y,z,held'), or "
        "'all' (o_A, as the paper writes it): COIL-Forward's and the curiosity baselines' distances, the successor "
        "features' cumulant phi(o_A) and the oracle's distance. Velocities are in world units per second, ten times "
        "a step's displacement: in Stacking Box a grab's velocity jump was most of what a learned forward model paid "
        "at grabs",
    )
    lr: float = param(3e-4, "learning rate of the reward's model (forward model, successor features, RND)", 1e-7, 1.0)
    change_batch: float = param(
        0.25,
        "fraction of each batch of the reward's model drawn from the stored transitions with the largest changes of "
        "an object's state (x, y, z, held...: all columns but velocities), that object as A; the rest uniform. No "
        "label is read. In Stacking Box a forward model on uniform batches never learns the rare stacking step, so "
        "eq. 1 pays its error there whichever box A lands on (measured offline, benchmarks/model_batches.py: a "
        "quarter of change rows halved the held-out stacking error); 0 draws uniform batches, as the paper does",
        0.0,
        1.0,
    )
    change_quantile: float = param(0.995, "the quantile of the change score above which a (transition, object) pair is a largest change", 0.0, 1.0)
    sf_gamma: float = param(
        0.5,
        "discount of the successor features (eq. 4; the paper gives none). At 0.5 A's next state weighs as much as "
        "all later ones; at 0.9 the counterfactual difference is mostly where the current policy would take A later, "
        "so holding A pays whether or not it ends on B (Stacking Box, boxes 1.5x, seed 0, 15k-35k steps: success "
        "0.02-0.12 at 0.9, 0.16-0.28 at 0.5)",
        0.0,
        0.9999,
    )
    tau: float = param(0.005, "Polyak rate of the successor features' target network", 0.0, 1.0)
    normalize: bool = param(True, "divide intrinsic rewards by their running root-mean-square", choices=(True, False))
    norm_momentum: float = param(0.01, "update rate of that running estimate", 0.0, 1.0)

    def __post_init__(self):
        validate(self)
        names = self.column_names
        if names is not None and (not all(names) or len(set(names)) != len(names)):
            raise ValueError(f"RewardConfig.columns must be 'all' or distinct comma-separated column names, got {self.columns!r}")

    @property
    def column_names(self) -> tuple[str, ...] | None:
        """The names in ``columns`` (None for 'all')."""
        return None if self.columns == "all" else tuple(name.strip() for name in self.columns.split(","))


@dataclass(frozen=True)
class TrainConfig:
    """One training run: which env and method, how long, how it is evaluated and saved."""

    env_id: str = param("coil/StackingBox-v0", "Gymnasium id of the environment")
    method: str = param("coil-forward", "the reward SAC optimises", choices=METHODS)
    num_objects: int | None = param(3, "objects in a coil env (None for other envs)", 2, 8, integer=True)
    object_scale: float = param(1.0, "size of the objects relative to the default (coil envs)", 0.25, 1.5)
    steps: int = param(20_000, "environment steps in all (a resumed run continues up to it)", 1, 10**9, integer=True)
    seed: int = param(0, "seed of the env, the networks and the sampling", 0, 2**31 - 1, integer=True)
    eval_every: int = param(2_500, "environment steps between evaluations (and checkpoints)", 1, 10**9, integer=True)
    eval_episodes: int = param(50, "episodes per evaluation, deterministic policy, random goals", 1, 10**6, integer=True)
    start_near: float = param(
        0.0,
        "fraction of training episodes (never evaluation ones) that start with A placed at most start_near_distance "
        "from B, elsewhere as drawn: a start-state curriculum (Florensa et al. 2017) for the rare carry onto B; it "
        "uses the goal's identity, not a reward (coil envs)",
        0.0,
        1.0,
    )
    start_near_distance: float = param(1.5, "largest distance (world units, centre to centre) of A from B in those episodes", 0.0, 100.0)
    start_near_grow: int = param(
        0,
        "environment steps over which that largest distance grows linearly from start_near_distance to the arena's "
        "diagonal, where a near start is an ordinary one: a reverse curriculum on a schedule (it reads no reward or "
        "success); 0 keeps the distance fixed",
        0,
        10**9,
        integer=True,
    )
    save_buffer: bool = param(
        False, "also save the replay buffer (DIR/buffer.pt, large) with every checkpoint, so a resume continues exactly", choices=(True, False)
    )
    threads: int = param(1, "torch threads (one per process is fastest on a 2-core machine)", 1, 256, integer=True)
    out: str = param("runs/latest", "directory for config.json, metrics.csv, checkpoints and the plot")
    init_from: str | None = param(
        None,
        "fine-tune: start from the networks, optimisers and reward model of this run directory's checkpoint "
        "(same network settings; any number and size of objects); the step count starts at 0",
    )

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
        kinds = {"train": TrainConfig, "sac": SACConfig, "net": NetConfig, "buffer": BufferConfig, "reward": RewardConfig}
        unknown = set(d) - set(kinds)
        if unknown:
            raise ValueError(f"unknown config sections {sorted(unknown)}; allowed: {sorted(kinds)}")
        sections = {}
        for k, v in d.items():
            allowed = {f.name for f in dataclasses.fields(kinds[k])}
            if set(v) - allowed:
                raise ValueError(f"unknown fields {sorted(set(v) - allowed)} in config section {k!r}; allowed: {sorted(allowed)}")
            sections[k] = kinds[k](**v)
        return cls(**sections)
