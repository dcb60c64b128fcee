"""mlmg: multi-layered motion graphs built from BVH clips, driven by Motion Script."""

from mlmg.bvh import load_bvh, load_bvhs, save_bvh
from mlmg.clip import Clip
from mlmg.errors import MlmgError
from mlmg.skeleton import Layer, Skeleton

__version__ = "0.1.0"

__all__ = ["Clip", "Layer", "MlmgError", "Skeleton", "load_bvh", "load_bvhs", "save_bvh", "__version__"]
