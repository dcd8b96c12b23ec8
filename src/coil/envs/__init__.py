"""coil's object-centric environments, registered with Gymnasium on ``import coil``.

Each observation is a ``Dict`` factored per object (``"objects"``: (N, D)), plus the agent and the
goal pair ``(A, B)``, which is all the networks and the replay buffer rely on.
"""

from gymnasium.envs.registration import register, registry

from coil.envs.magnetic_blocks import MagneticBlocksEnv
from coil.envs.stacking_box import StackingBoxEnv, StackingBoxV0Env

__all__ = ["StackingBoxEnv", "StackingBoxV0Env", "MagneticBlocksEnv", "ENV_IDS"]

ENV_IDS = ("coil/StackingBox-v1", "coil/MagneticBlocks-v0")
"""The current version of each env; ``coil/StackingBox-v0`` stays registered for older runs."""

for env_id, entry_point, max_episode_steps in (
    ("coil/StackingBox-v1", "coil.envs.stacking_box:StackingBoxEnv", 100),
    ("coil/StackingBox-v0", "coil.envs.stacking_box:StackingBoxV0Env", 100),
    ("coil/MagneticBlocks-v0", "coil.envs.magnetic_blocks:MagneticBlocksEnv", 150),
):
    if env_id not in registry:
        register(id=env_id, entry_point=entry_point, max_episode_steps=max_episode_steps, kwargs={"num_objects": 4, "object_scale": 1.0})
