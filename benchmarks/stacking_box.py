"""Stacking Box results (the paper's Figure 3, left): every method, several seeds, resumable.

COIL-Forward and COIL-SF (3 seeds) and the baselines Sparse-GT, Forward-Curiosity, SID and RND
(2 seeds) on 3 objects, 150,000 environment steps each (the targets: COIL-Forward at least 0.9,
COIL-SF at least 0.8, the curiosity baselines below), and one seed of the simulator oracle, the
exact counterfactual reward for every goal: what this SAC makes of a perfect reward. On this
2-core CPU a run takes about two hours with two side by side, so the campaign spans sessions; its
runs are ``coil sweep``'s trials, kept and resumed as ``campaign.py`` says. ``--object-scale 1.5``
runs the same campaign with boxes 1.5 times as large (1.05 wide instead of 0.7), in its own
``stacking_box_x1.5`` runs and results: at the default size what limits COIL-Forward is the
approach to A (the cursor stops just off A's footprint), not the interaction (see the README).
``--objects 4`` (or ``3 4``) plans the paper's 4-object setting too, in the same runs folder and
table. Usage::

    python benchmarks/stacking_box.py [--objects 3 [4]] [--steps 150000] [--object-scale 1.5] [--minutes 150] [--jobs N | --address auto] [--report]
"""

from __future__ import annotations

from campaign import Campaign, main

CAMPAIGN = Campaign(name="stacking_box", env_id="coil/StackingBox-v1", title="Stacking Box", upper_bounds=("oracle",))

if __name__ == "__main__":
    main(CAMPAIGN, __doc__.split("\n\n")[0], steps=150_000, objects=[3])
