"""coil's object-centric environments, registered with Gymnasium on ``import coil``.

Each observation is a ``Dict`` factored per object (``"objects"``: (N, D)), plus the agent and the
goal pair ``(A, B)``, which is all the networks and the replay buffer rely on.
"""

from gymnasium.envs.registration import register, registry

from coil.envs.magnetic_blocks import MagneticBlocksEnv
from coil.envs.stacking_box import StackingBoxEnv

__all__ = ["StackingBoxEnv", "MagneticBlocksEnv", "ENV_IDS"]

ENV_IDS = ("coil/StackingBox-v0", "coil/MagneticBlocks-v0")

if "coil/StackingBox-v0" not in registry:
    register(
        id="coil/StackingBox-v0",
        entry_point="coil.envs.stacking_box:StackingBoxEnv",
        max_episode_steps=100,
        kwargs={"num_objects": 4, "object_scale": 1.0},
    )

if "coil/MagneticBlocks-v0" not in registry:
    register(
        id="coil/MagneticBlocks-v0",
        entry_point="coil.envs.magnetic_blocks:MagneticBlocksEnv",
        max_episode_steps=150,
        kwargs={"num_objects": 4, "object_scale": 1.0},
    )
