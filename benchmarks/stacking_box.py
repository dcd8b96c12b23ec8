"""Stacking Box results (the paper's Figure 3, left): every method, several seeds, resumable.

COIL-Forward and COIL-SF (3 seeds) and the baselines Sparse-GT, Forward-Curiosity, SID and RND
(2 seeds) on 3 objects, 150,000 environment steps each (issue 30's targets: the oracle at least
0.95, COIL-Forward at least 0.9, COIL-SF at least 0.8, every baseline below both), and 2 seeds of
the simulator oracle, the exact counterfactual reward for every goal: what this SAC makes of a
perfect reward. A run takes 40-60 minutes beside another on this 2-core CPU, so the campaign spans
sessions; its runs are ``coil sweep``'s trials, kept and resumed as ``campaign.py`` says.
``--object-scale 1.5`` runs the same campaign with boxes 1.5 times as large (1.05 wide instead of
0.7), in its own ``stacking_box_x1.5`` runs and results. ``--env coil/StackingBox-v0`` reads the
records made with the point grab of v0 (``stacking_box_v0[_x1.5]``, before 2026-12-21).
``--objects 4`` (or ``3 4``) plans the paper's 4-object setting too, in the same runs folder and
table. Usage::

    python benchmarks/stacking_box.py [--objects 3 [4]] [--steps 150000] [--object-scale 1.5] [--env ID] [--minutes 150] [--jobs N | --address auto] [--report]
"""

from __future__ import annotations

from campaign import Campaign, main

CAMPAIGN = Campaign(name="stacking_box", env_id="coil/StackingBox-v1", title="Stacking Box", upper_bounds=("oracle",))

if __name__ == "__main__":
    main(CAMPAIGN, __doc__.split("\n\n")[0], steps=150_000, objects=[3])
