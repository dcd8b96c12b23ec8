"""Magnetic Blocks results (the paper's Figure 3, right): every method, several seeds, resumable.

COIL-SF first (the paper's claim: the only method that learns to connect the goal blocks), then
COIL-Forward, Sparse-GT, Forward-Curiosity, SID and RND, on 3 objects (then 4), up to 1,000,000
environment steps each (the target: COIL-SF at least 0.5 and clearly above every baseline). At
about 20 steps per second per run on this 2-core CPU a full run is about 14 hours: the campaign
spans many sessions, or a cluster (``--address``; see ``campaign.py`` for how runs are kept and
resumed). Usage::

    python benchmarks/magnetic_blocks.py [--objects 3] [--steps 1000000] [--minutes 150] [--jobs N | --address auto] [--report]
"""

from __future__ import annotations

from campaign import Campaign, main

CAMPAIGN = Campaign(
    name="magnetic_blocks", env_id="coil/MagneticBlocks-v0", title="Magnetic Blocks", coil_methods=("coil-sf", "coil-forward")
)

if __name__ == "__main__":
    main(CAMPAIGN, __doc__.split("\n\n")[0], steps=1_000_000, objects=[3])
