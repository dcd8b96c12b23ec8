"""coil's object-centric environments, registered with Gymnasium on ``import coil``.

Each observation is a ``Dict`` factored per object (``"objects"``: (N, D)), plus the agent and the
goal pair ``(A, B)``, which is all the networks and the replay buffer rely on.
"""

from gymnasium.envs.registration import register, registry

from coil.envs.magnetic_blocks import MagneticBlocksEnv
from coil.envs.stacking_box import StackingBoxEnv

__all__ = ["StackingBoxEnv", "MagneticBlocksEnv", "ENV_IDS"]

ENV_IDS = ("coil/StackingBox-v0", "coil/MagneticBlocks-v0")

for env_id, entry_point, max_episode_steps in (
    ("coil/StackingBox-v0", "coil.envs.stacking_box:StackingBoxEnv", 100),
    ("coil/MagneticBlocks-v0", "coil.envs.magnetic_blocks:MagneticBlocksEnv", 150),
):
    if env_id not in registry:
        register(id=env_id, entry_point=entry_point, max_episode_steps=max_episode_steps, kwargs={"num_objects": 4, "object_scale": 1.0})
