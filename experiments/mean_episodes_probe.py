"""Probe of the data in the grab diagnostic (issue 30): a quarter of the training episodes played
with the policy's mean action.

``park_probe.py`` finds the deterministic policy parking beside A where its critic values parking
as much as stepping in (within about 1%), although from there the deterministic policy never
succeeds and the sampled one seldom does. SAC collects with sampled actions only, so the states
where the mean action parks are ones the replay barely holds, and their Q is extrapolated from
the states around them, where the grab follows. If that is the cause, episodes played with the
mean action put the park points in the replay with their real continuation (SAC learns off
policy; the targets still bootstrap from sampled actions), and the critic should learn that
parking is worth less than stepping in.

This patches ``coil.trainer.Run`` for this process only: at every reset of the training env an
episode is drawn to use the mean action with probability ``FRACTION`` (a generator seeded by the
run's seed; warm-up steps stay uniform random, evaluation is untouched), then runs
``grab_diagnostic.py`` as usual (the record goes to
``experiments/results/grab_diagnostic/mean-episodes/``, or ``--tag``'s). Usage::

    python experiments/mean_episodes_probe.py --env v1 --seeds 0 1 --steps 60000 --tag mean-episodes-long60k
"""

from __future__ import annotations

import sys

import gymnasium as gym
import numpy as np

import coil.trainer
import grab_diagnostic

FRACTION = 0.25  # one episode in four: the evaluation policy's states covered, exploration kept


class MeanEpisodes(gym.Wrapper):
    """Draws at each reset whether the coming episode is played with the mean action."""

    def __init__(self, env: gym.Env, seed: int):
        super().__init__(env)
        self.rng, self.mean_action = np.random.default_rng(seed), False

    def reset(self, **kwargs):
        self.mean_action = bool(self.rng.random() < FRACTION)
        return self.env.reset(**kwargs)


PLAIN_INIT = coil.trainer.Run.__init__


def init_with_mean_episodes(self, config) -> None:
    PLAIN_INIT(self, config)
    self.env = env = MeanEpisodes(self.env, config.train.seed)
    act = self.agent.act
    self.agent.act = lambda obs, deterministic=False: act(obs, deterministic or env.mean_action)


def main() -> None:
    coil.trainer.Run.__init__ = init_with_mean_episodes
    if "--tag" not in sys.argv:
        sys.argv += ["--tag", "mean-episodes"]
    grab_diagnostic.main()


if __name__ == "__main__":
    main()
