"""Probes of the critic in the grab diagnostic (issue 30, hypotheses (b) and (d)): a changed
critic, patched into ``coil.nets`` for this process only, then ``grab_diagnostic.py`` as usual.

The diagnostic's baseline found the two critic heads disagreeing on the best direction by 27-41
degrees (a `/tmp` probe on its checkpoints): the critics' aim is noise more than bias. These
probes change how noisy a critic head is:

- ``layernorm``: a LayerNorm after every hidden layer of both critic heads (as RLPD, Ball et al.
  2023, whose critics keep stable at high update ratios with it).

Usage (the record goes to ``experiments/results/grab_diagnostic/PROBE/``)::

    python experiments/critic_probe.py layernorm --env v1 --seeds 0 1
"""

from __future__ import annotations

import sys

from torch import nn

import coil.nets
import coil.sac
import grab_diagnostic


def mlp_with_layernorm(in_dim: int, hidden: int, out_dim: int, layers: int) -> nn.Sequential:
    """``coil.nets.mlp`` with a LayerNorm before each ReLU."""
    mods, d = [], in_dim
    for _ in range(layers):
        mods += [nn.Linear(d, hidden), nn.LayerNorm(hidden), nn.ReLU()]
        d = hidden
    mods.append(nn.Linear(d, out_dim))
    return nn.Sequential(*mods)


class LayerNormCritic(coil.nets.TwinCritic):
    def __init__(self, encoder: nn.Module, action_dim: int, config):
        nn.Module.__init__(self)  # not TwinCritic's: the same random draws as its heads, in the same order
        self.encoder = encoder
        self.q1 = mlp_with_layernorm(encoder.out_dim + action_dim, config.hidden, 1, config.mlp_layers)
        self.q2 = mlp_with_layernorm(encoder.out_dim + action_dim, config.hidden, 1, config.mlp_layers)


PROBES = {"layernorm": LayerNormCritic}


def main() -> None:
    if len(sys.argv) < 2 or sys.argv[1] not in PROBES:
        raise SystemExit(f"usage: critic_probe.py PROBE [grab_diagnostic options]; PROBE one of {sorted(PROBES)}")
    probe = sys.argv.pop(1)
    coil.sac.TwinCritic = PROBES[probe]  # what SAC builds its critic from
    sys.argv += ["--tag", probe]
    grab_diagnostic.main()


if __name__ == "__main__":
    main()
