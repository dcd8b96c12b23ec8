"""The replay buffer of factored transitions, the counterfactual intervention on object B, and
hindsight goals.

COIL (AAAI-24), "Learning Interaction Skills with Counterfactual Forward Model": "an easy yet
effective way to yield in-distribution randomization is to randomly sample an object state from
the replay buffer"; adding Gaussian noise to o_B is the alternative the paper mentions.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from coil.config import BufferConfig


class Obs(NamedTuple):
    """A batch of factored observations as tensors: what every network reads."""

    objects: torch.Tensor  # (B, N, D)
    agent: torch.Tensor  # (B, Da); (B, 0) for plain observations
    goal: torch.Tensor  # (B, 2) int64: the indices of A and B


class Batch(NamedTuple):
    """A batch of transitions as tensors; object observations are (B, N, D)."""

    objects: torch.Tensor  # (B, N, D)
    agent: torch.Tensor  # (B, Da)
    goal: torch.Tensor  # (B, 2) int64: (A, B)
    action: torch.Tensor  # (B, Dact)
    reward: torch.Tensor  # (B,) the environment's own reward
    next_objects: torch.Tensor  # (B, N, D)
    next_agent: torch.Tensor  # (B, Da)
    done: torch.Tensor  # (B,) 1.0 where the episode terminated (not truncated): no bootstrap
    extras: dict[str, torch.Tensor]  # per-transition info kept for analysis, e.g. state labels

    @property
    def obs(self) -> Obs:
        return Obs(self.objects, self.agent, self.goal)

    @property
    def next_obs(self) -> Obs:
        return Obs(self.next_objects, self.next_agent, self.goal)


def factored(obs) -> dict[str, np.ndarray]:
    """coil's observation dict; a plain vector observation becomes one 'object', no agent, goal (0, 0)."""
    if isinstance(obs, dict):
        return obs
    return {
        "objects": np.asarray(obs, dtype=np.float32).reshape(1, -1),
        "agent": np.zeros(0, dtype=np.float32),
        "goal": np.zeros(2, dtype=np.int64),
    }


def other_objects(a: np.ndarray, num_objects: int, rng: np.random.Generator) -> np.ndarray:
    """For each index in ``a``, a uniformly random object index other than it (a B for that A)."""
    return (a + rng.integers(1, num_objects, size=len(a))) % num_objects


def relabel_goals(goal: np.ndarray, fraction: float, num_objects: int, rng: np.random.Generator, hindsight: np.ndarray | None = None) -> np.ndarray:
    """Goals (B, 2) with each row, with probability ``fraction``, replaced by a new goal, as
    hindsight relabelling does (Andrychowicz et al. 2017): a reward computed from the transition
    then teaches other goals from it too. The new goal is the row's ``hindsight`` (B, 2) goal where
    it has one (:meth:`ReplayBuffer.hindsight`: the object held now or next as A, where it is let
    go as B), so carrying X onto Y teaches the goal (X, Y); -1 entries are drawn uniformly (a
    random A, a random other B)."""
    goal = goal.copy()
    rows = rng.random(len(goal)) < fraction
    a = rng.integers(0, num_objects, size=len(goal))
    if hindsight is not None:
        a = np.where(hindsight[:, 0] >= 0, hindsight[:, 0], a)
    b = other_objects(a, num_objects, rng)
    if hindsight is not None:
        b = np.where((hindsight[:, 0] >= 0) & (hindsight[:, 1] >= 0) & (hindsight[:, 1] != a), hindsight[:, 1], b)
    goal[rows] = np.stack([a, b], axis=1)[rows]
    return goal


def held_object(objects: np.ndarray, held_column: int) -> np.ndarray:
    """The index of the held object in each of (T, N, D) object rows, -1 where none is held."""
    flags = objects[:, :, held_column] > 0.5
    return np.where(flags.any(1), flags.argmax(1), -1)


def object_columns(env) -> tuple[str, ...]:
    """The names of a coil env's object columns (empty for other envs): "held" and "z" matter."""
    return tuple(getattr(env.unwrapped, "object_columns", ()))


VELOCITY_COLUMNS = ("vx", "vy", "omega")
"""Object columns a change score leaves out: a push or a grab changes velocities at every step, so
they would fill the largest changes with grabs (velocities are ten times a step's displacement)."""

CHANGE_QUANTILE = 0.995
"""A (transition, object) pair is one of the largest changes at or above this quantile of the
change score (:func:`largest_changes`): in Stacking Box the top 0.5% hold most stackings."""


def largest_changes(objects: np.ndarray, next_objects: np.ndarray, columns: np.ndarray, quantile: float) -> np.ndarray:
    """The (transition, object) pairs whose squared change of ``columns`` between s and s' is at or
    above its ``quantile`` over all pairs (and not zero): (M, 2) int64, in row order.

    ``objects`` and ``next_objects`` are (T, N, D). The selection reads no label and no reward:
    in Stacking Box the 0.5% largest changes hold most of a buffer's stackings."""
    change = ((next_objects[:, :, columns] - objects[:, :, columns]) ** 2).sum(-1)  # (T, N)
    threshold = max(float(np.quantile(change, quantile)), 1e-6) if change.size else 1e-6
    return np.argwhere(change >= threshold)


class ReplayBuffer:
    """A NumPy ring buffer of object-centric transitions, stored as float32.

    Plain vector observations fit too: store them as ``objects`` of shape (1, D) with an empty
    agent and goal (see :meth:`for_spaces`).
    """

    ARRAYS = ("objects", "next_objects", "agent", "next_agent", "goal", "action", "reward", "done")
    """The stored arrays, one row per transition (``extras`` come on top)."""

    def __init__(
        self,
        num_objects: int,
        object_dim: int,
        agent_dim: int,
        action_dim: int,
        config: BufferConfig = BufferConfig(),
        extras: dict[str, tuple[tuple[int, ...], np.dtype]] | None = None,
        device: str | torch.device = "cpu",
        object_columns: tuple[str, ...] = (),
    ):
        self.config = config
        self.object_columns = tuple(object_columns)  # names of the object columns, where known (coil's envs)
        self.held_column = self.object_columns.index("held") if "held" in self.object_columns else None
        self.z_column = self.object_columns.index("z") if "z" in self.object_columns else None  # stack level
        self.capacity = c = config.capacity
        self.device = torch.device(device)
        self.objects = np.zeros((c, num_objects, object_dim), dtype=np.float32)
        self.next_objects = np.zeros((c, num_objects, object_dim), dtype=np.float32)
        self.agent = np.zeros((c, agent_dim), dtype=np.float32)
        self.next_agent = np.zeros((c, agent_dim), dtype=np.float32)
        self.goal = np.zeros((c, 2), dtype=np.int16)
        self.action = np.zeros((c, action_dim), dtype=np.float32)
        self.reward = np.zeros(c, dtype=np.float32)
        self.done = np.zeros(c, dtype=np.float32)
        self.extras = {k: np.zeros((c, *shape), dtype=dtype) for k, (shape, dtype) in (extras or {}).items()}
        self.pos = 0  # where the next transition goes
        self.size = 0
        # the columns of an object's change score (all but velocities) and the cached largest changes
        self.change_columns = np.array([i for i in range(object_dim) if i >= len(self.object_columns) or self.object_columns[i] not in VELOCITY_COLUMNS])
        self._adds = 0  # transitions ever added, which dates the cached arrays below
        self._written = np.zeros(c, dtype=np.int64)  # the value of _adds that wrote each row
        self._cache: dict[str, tuple] = {}  # name -> (adds when computed, array), see _cached

    def __len__(self) -> int:
        return self.size

    @property
    def nbytes(self) -> int:
        """Memory held by the stored arrays (allocated for the full capacity)."""
        arrays = [getattr(self, name) for name in self.ARRAYS] + list(self.extras.values())
        return sum(a.nbytes for a in arrays)

    def add(self, obs: dict, action, reward: float, next_obs: dict, terminated: bool, extras: dict | None = None) -> None:
        """Store one transition; ``obs`` and ``next_obs`` are the env's observations."""
        obs, next_obs = factored(obs), factored(next_obs)
        i = self.pos
        self.objects[i] = obs["objects"]
        self.agent[i] = obs["agent"]
        self.goal[i] = obs["goal"]
        self.action[i] = action
        self.reward[i] = reward
        self.next_objects[i] = next_obs["objects"]
        self.next_agent[i] = next_obs["agent"]
        self.done[i] = float(terminated)
        for k, v in (extras or {}).items():
            self.extras[k][i] = v
        self.pos = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)
        self._adds += 1
        self._written[i] = self._adds

    def sample(self, batch_size: int, rng: np.random.Generator, relabel: float = 0.0, changes: float = 0.0) -> Batch:
        """A uniform batch of stored transitions (with replacement); a fraction ``relabel`` of its
        rows gets a new goal: its hindsight goal where it has one, else a random one (see
        :meth:`hindsight` and :func:`relabel_goals`).

        With ``changes`` > 0, that fraction of the rows (the first ones) comes instead from the
        stored transitions with the largest changes of an object's state (:func:`largest_changes`,
        all pairs weighted equally), that object as A and the stored B as B (another object where
        the stored B is that object): batches for the reward's model, rich in the rare steps it
        predicts worst."""
        idx = self._starts(batch_size, rng)
        goal = self._goals(idx, rng, relabel)
        m = int(round(changes * batch_size))
        if m > 0:
            if self.objects.shape[1] < 2:
                raise ValueError("change-rich batches need observations of two or more objects (A and B)")
            pool = self.change_pool()
            if len(pool):
                pick = pool[rng.integers(0, len(pool), size=m)]
                idx[:m] = pick[:, 0]
                a, b = pick[:, 1], self.goal[pick[:, 0], 1].astype(np.int64)
                clash = b == a
                b[clash] = other_objects(a[clash], self.objects.shape[1], rng)
                goal[:m] = np.stack([a, b], axis=1)
        return self._batch(idx, goal)

    def all_transitions(self) -> Batch:
        """Every stored transition once, with its own goal (for analyses; training samples)."""
        idx = np.arange(self.size)
        return self._batch(idx, self.goal[idx].astype(np.int64))

    def _cached(self, name: str, compute) -> tuple[np.ndarray, np.ndarray]:
        """``compute()``, an array derived from the stored rows, kept until 1% of the buffer (at
        least 1,000 transitions) was added since it was computed; and a function of row indices
        that tells which rows it describes (not written since, nor overwritten once the ring wrapped)."""
        hit = self._cache.get(name)
        if hit is None or self._adds - hit[0] >= max(1000, self.size // 100):
            hit = self._cache[name] = (self._adds, compute())
        computed_at, array = hit
        return array, lambda rows: self._written[rows] <= computed_at

    def change_pool(self) -> np.ndarray:
        """The stored (row, object) pairs with the largest changes (:func:`largest_changes`), cached;
        rows overwritten since are left out."""
        n = self.size
        pool, current = self._cached("change_pool", lambda: largest_changes(self.objects[:n], self.next_objects[:n], self.change_columns, CHANGE_QUANTILE))
        return pool if self.size < self.capacity else pool[current(pool[:, 0])]

    def _follows(self, prev: np.ndarray, cur: np.ndarray) -> np.ndarray:
        """Whether row ``cur`` is the step after row ``prev`` in one episode: it was written, it is
        not the write position, ``prev`` did not terminate, and ``cur`` begins at ``prev``'s next state."""
        return (
            (cur < self.size)
            & (cur != self.pos)
            & (self.done[prev] == 0)
            & (self.next_objects[prev] == self.objects[cur]).all(axis=(1, 2))
            & (self.next_agent[prev] == self.agent[cur]).all(axis=1)
        )

    def hindsight(self, rows: np.ndarray | None = None) -> np.ndarray:
        """(size, 2) int64, hindsight goals for the stored rows (or for ``rows``): column 0 is the object held in a
        row's state or, if none, the next one held (in its next state or later in the same
        episode); column 1 is the object nearest to it (x, y and the stack level z where there is
        one) in the next state of the step at which the cursor next lets it go (a stacking puts it
        on that object). -1 where the episode holds nothing later, lets nothing go, or is still
        running past the newest row. Needs a 'held' column (and 'x', 'y'
        for column 1). Cached: rows written since the last computation read -1."""
        if self.held_column is None:
            raise ValueError(f"hindsight goals need objects with a 'held' column, got {self.object_columns}")
        goals, current = self._cached("hindsight", self._compute_hindsight)
        rows = np.arange(self.size) if rows is None else np.asarray(rows)
        known = current(rows)  # False for the rows written since (new, or overwritten once the ring wrapped)
        return np.where(known[:, None], goals[np.minimum(rows, len(goals) - 1)] if len(goals) else -1, -1)

    def _compute_hindsight(self) -> np.ndarray:
        n = self.size
        if n == 0:
            return np.zeros((0, 2), dtype=np.int64)
        order = np.arange(n) if n < self.capacity else (self.pos + np.arange(n)) % self.capacity  # oldest first
        rows = np.arange(n)
        episode = np.concatenate([[0], np.cumsum(~self._follows(order[:-1], order[1:]))])

        def first_from(mask: np.ndarray) -> np.ndarray:  # the first row at or after each where mask holds, in its episode (else n)
            first = np.minimum.accumulate(np.where(mask, rows, n)[::-1])[::-1]
            ok = first < n
            ok[ok] = episode[first[ok]] == episode[ok]
            return np.where(ok, first, n)

        held_now = held_object(self.objects[order], self.held_column)
        held_next = held_object(self.next_objects[order], self.held_column)
        grab = first_from(held_next >= 0)
        a = np.where(held_now >= 0, held_now, np.where(grab < n, held_next[np.minimum(grab, n - 1)], -1))
        b = np.full(n, -1, dtype=np.int64)
        if {"x", "y"} <= set(self.object_columns):
            kept = self.next_objects[order, np.maximum(held_now, 0), self.held_column] > 0.5
            release = np.flatnonzero((held_now >= 0) & ~kept)  # rows whose held object is let go
            let_go = held_now[release]
            position = [self.object_columns.index(c) for c in ("x", "y", "z") if c in self.object_columns]
            place = self.next_objects[order[release]][:, :, position]  # z too: a tower's boxes share x, y
            distance = ((place - place[np.arange(len(release)), let_go][:, None]) ** 2).sum(-1)
            distance[np.arange(len(release)), let_go] = np.inf
            nearest = np.full(n, -1, dtype=np.int64)
            nearest[release] = distance.argmin(1)
            is_release = np.zeros(n, dtype=bool)
            is_release[release] = True
            after = first_from(is_release)  # the first release at or after each row
            later = np.append(np.where(episode[1:] == episode[:-1], after[1:], n), n)  # ... strictly after
            # A's release: the first at or after this row if A is held here, else the first after its grab
            k = np.where(held_now >= 0, after, np.where(grab < n, later[np.minimum(grab, n - 1)], n))
            b = np.where(k < n, nearest[np.minimum(k, n - 1)], -1)
        result = np.empty((n, 2), dtype=np.int64)
        result[order] = np.stack([a, b], axis=1)
        return result

    def _starts(self, batch_size: int, rng: np.random.Generator) -> np.ndarray:
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        return rng.integers(0, self.size, size=batch_size)

    def _goals(self, idx: np.ndarray, rng: np.random.Generator, relabel: float) -> np.ndarray:
        goal = self.goal[idx].astype(np.int64)
        if relabel > 0:
            hindsight = self.hindsight(idx) if self.held_column is not None else None  # (B, 2)
            goal = relabel_goals(goal, relabel, self.objects.shape[1], rng, hindsight)
        return goal

    def _batch(self, idx: np.ndarray, goal: np.ndarray) -> Batch:
        t = self._tensor
        return Batch(
            objects=t(self.objects[idx]),
            agent=t(self.agent[idx]),
            goal=t(goal),
            action=t(self.action[idx]),
            reward=t(self.reward[idx]),
            next_objects=t(self.next_objects[idx]),
            next_agent=t(self.next_agent[idx]),
            done=t(self.done[idx]),
            extras={k: t(v[idx]) for k, v in self.extras.items()},
        )

    def _tensor(self, array: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(array).to(self.device, non_blocking=True)

    def sample_object_states(self, shape: tuple[int, ...], rng: np.random.Generator) -> torch.Tensor:
        """Object states drawn from random object rows of random stored transitions: (*shape, D)."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        n = int(np.prod(shape))
        rows = rng.integers(0, self.size, size=n)
        which = rng.integers(0, self.objects.shape[1], size=n)
        return self._tensor(self.objects[rows, which].reshape(*shape, -1))

    def counterfactual(self, o_b: torch.Tensor, k: int, rng: np.random.Generator, o_b_next: torch.Tensor | None = None) -> torch.Tensor:
        """K counterfactual states o_B~ for each row of ``o_b`` (B, D): (B, K, D).

        The ``'buffer'`` intervention draws in-distribution states from the buffer; ``'gaussian'``
        adds noise of ``noise_std`` to o_B. Where objects can be held (a "held" column), B elsewhere
        is a free object, and a B held now or grabbed at this step (held in ``o_b_next``) keeps its
        state: it moves with the agent, so moving it would intervene on the agent, and "had the held
        B been elsewhere" would pay holding B over A (docs/results.md, "The defaults and why").
        ``BufferConfig.move_held`` moves them all, as the paper's plain sampling does."""
        if self.config.intervention == "buffer":
            o_cf = self.sample_object_states((o_b.shape[0], k), rng)  # (B, K, D)
        else:
            noise = torch.from_numpy(rng.standard_normal((o_b.shape[0], k, o_b.shape[1]), dtype=np.float32))
            o_cf = o_b.unsqueeze(1) + self.config.noise_std * noise.to(o_b.device)  # (B, K, D)
        if self.held_column is None:
            return o_cf
        o_cf[..., self.held_column] = 0.0
        if self.config.move_held:
            return o_cf
        held = o_b[:, self.held_column] > 0.5  # (B,)
        if o_b_next is not None:
            held |= o_b_next[:, self.held_column] > 0.5
        return torch.where(held[:, None, None], o_b.unsqueeze(1), o_cf)  # (B, K, D)

    @classmethod
    def for_spaces(cls, observation_space, action_space, config: BufferConfig = BufferConfig(), **kwargs) -> "ReplayBuffer":
        """A buffer shaped for an env: a coil Dict observation, or a plain Box observation.
        (Pass ``object_columns=object_columns(env)`` for coil's envs.)"""
        from gymnasium import spaces

        if isinstance(observation_space, spaces.Dict):
            n, d = observation_space["objects"].shape
            return cls(n, d, observation_space["agent"].shape[0], action_space.shape[0], config, **kwargs)
        return cls(1, int(np.prod(observation_space.shape)), 0, action_space.shape[0], config, **kwargs)
