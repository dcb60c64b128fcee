"""Motion data, before any graph: the skeleton, clips, BVH in and out, glTF out, quaternions (and
their scalar twins for numba), the planar alignment, the files' up axis, resampling, legs and
foot contacts, and which joints beside the figure an alignment moves."""

from mlmg.motion.bvh import format_bvh, load_bvh, load_bvhs, save_bvh
from mlmg.motion.clip import Clip
from mlmg.motion.gltf import save_gltf
from mlmg.motion.skeleton import Layer, Skeleton, forward_kinematics

__all__ = ["Clip", "Layer", "Skeleton", "format_bvh", "forward_kinematics", "load_bvh", "load_bvhs", "save_bvh",
           "save_gltf"]
