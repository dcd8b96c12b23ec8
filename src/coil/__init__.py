"""coil: Counterfactual Object Interaction Learning (COIL, AAAI-24) in compact PyTorch.

``import coil`` registers the environments (``coil/StackingBox-v1``, ``coil/MagneticBlocks-v0``) with
Gymnasium; ``coil.train(config)`` trains a skill (see ``coil.trainer``).
"""

from coil import envs
from coil.envs import ENV_IDS

__version__ = "0.1.0"
__all__ = ["envs", "ENV_IDS", "train", "__version__"]


def __getattr__(name: str):
    # coil.train(config) without importing torch on a plain ``import coil``
    if name == "train":
        from coil.trainer import train

        return train
    raise AttributeError(f"module 'coil' has no attribute {name!r}")
