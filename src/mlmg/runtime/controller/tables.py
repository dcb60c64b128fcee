"""A graph as the flat arrays the stepping kernels read: every clip's frames end to end, each
clip's heading and the world rotation of every layer's root joint and the periods (written per
clip when first needed), each layer's transition columns (as held, not copied), each layer's
joints and chains as index arrays. Made once per graph and shared by every controller and crowd
playing it (like ``GraphFeatures``, it keeps no reference to the graph)."""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING

import numpy as np

from mlmg.graph.multilayer import MultiLayerGraph
from mlmg.runtime.blend import source_weights
from mlmg.runtime.controller.blend_length import MAX_WINDOWS
from mlmg.runtime.controller.kernels import FootTables, KernelTables
from mlmg.runtime.footlock import FootLock
from mlmg.runtime.pose_jit import follow_rows, moved_rows

if TYPE_CHECKING:
    from mlmg.runtime.controller.features import GraphFeatures


def end_to_end(parts: list[np.ndarray]) -> np.ndarray:
    """``parts`` stacked as one float64 array: read in place when they already lie end to end in
    memory (the clips of a graph file, memory-mapped), so a large library's frames are not copied."""
    first, rows = parts[0], sum(p.shape[0] for p in parts)
    pointer, owner = first.ctypes.data, _owner(first)
    in_place = first.dtype == np.float64
    for p in parts:  # one buffer (which the view keeps alive), each part right after the last
        in_place = (in_place and p.flags.c_contiguous and p.ctypes.data == pointer and p.shape[1:] == first.shape[1:]
                    and _owner(p) is owner)
        pointer += p.nbytes
    if not in_place:
        # read-only like the in-place view: numba types the two apart, and a graph built in memory
        # (the demo) must leave in its cache the kernels a graph loaded from a file (serve) runs
        out = np.ascontiguousarray(np.concatenate(parts), dtype=np.float64)
        out.flags.writeable = False
        return out
    return np.lib.stride_tricks.as_strided(first, shape=(rows, *first.shape[1:]), writeable=False)


def _owner(array: np.ndarray) -> object:
    """The object that owns an array's memory (the end of its chain of bases)."""
    while isinstance(array, np.ndarray) and array.base is not None:
        array = array.base
    return array


class GraphTables:
    """Flat, contiguous arrays of one graph (see the module docstring); made by
    ``GraphFeatures.tables`` and kept there. ``kernel`` and ``foot`` are what the kernels read."""

    def __init__(self, graph: MultiLayerGraph, features: GraphFeatures):
        sk = graph.skeleton
        n_layers = len(graph.layers)
        self.n_joints = sk.n_joints
        self.n_layers = n_layers
        self.n_clips = len(graph.clips)
        self.window = graph.window
        self.fps = float(graph.fps)
        self.root = graph.root_layer
        self.clip_start = np.concatenate([[0], np.cumsum([c.n_frames for c in graph.clips])]).astype(np.int64)
        self.clip_rot = end_to_end([c.rotations for c in graph.clips])
        self.clip_trans = end_to_end([c.translations for c in graph.clips])
        rigs = features.layers
        self.root_joint = np.array([rig.root_joint for rig in rigs], dtype=np.int64)
        # the clips' rhythms, written per clip by ``fill`` before a kernel may read them
        self._rhythms = features.rhythms
        self._filled = np.zeros(self.n_clips, dtype=bool)
        self.heading = np.zeros(int(self.clip_start[-1]))
        self.root_world = np.zeros((int(self.clip_start[-1]), n_layers, 4))
        self.period = np.full(self.n_clips, np.nan)
        self.last_node = np.ascontiguousarray(np.stack([rig.last_node for rig in rigs]), dtype=np.int64)
        # each layer's transition columns as they are held (no copy): a tuple of arrays per column,
        # indexed by layer, then by the layer's transition
        tables = [lg.graph.transitions for lg in graph.layers]

        def column(name: str, dtype: type) -> tuple[np.ndarray, ...]:
            return tuple(np.ascontiguousarray(getattr(t, name), dtype=dtype) for t in tables)

        self.src_clip, self.src_frame = column("src_clip", np.int32), column("src_frame", np.int32)
        self.dst_clip, self.dst_frame = column("dst_clip", np.int32), column("dst_frame", np.int32)
        self.theta, self.x0, self.z0 = column("theta", np.float64), column("x0", np.float64), column("z0", np.float64)
        widest = max(rig.joints.size for rig in rigs)
        self.layer_joints = np.zeros((n_layers, widest), dtype=np.int64)
        self.layer_size = np.array([rig.joints.size for rig in rigs], dtype=np.int64)
        deepest = max(1, max(len(rig.attach_chain) for rig in rigs))
        self.attach_chain = np.zeros((n_layers, deepest), dtype=np.int64)
        self.attach_size = np.array([len(rig.attach_chain) for rig in rigs], dtype=np.int64)
        for li, rig in enumerate(rigs):
            self.layer_joints[li, : rig.joints.size] = rig.joints
            self.attach_chain[li, : len(rig.attach_chain)] = rig.attach_chain
        # a row's blend frames hold, side by side, every joint for the whole body and each part's
        # own joints (the only ones its composition reads): slot_offset[li] is where layer li's begin
        sizes = np.where(np.arange(n_layers) == self.root, self.n_joints, self.layer_size)
        self.slot_offset = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        self.slot_width = int(sizes.sum())
        self.longest_blend = MAX_WINDOWS * self.window  # a blend's frames (blend_length)
        self.moved = moved_rows(sk, graph.aligned_joints)  # the joints an alignment moves
        self.follow = follow_rows(sk, graph.helper_targets)  # helpers kept on their joints
        self.order = np.asarray(graph.tree.order, dtype=np.int64)
        self.parents = np.asarray(graph.tree.parents, dtype=np.int64)
        self.source_weights = np.ascontiguousarray(source_weights(graph.window), dtype=np.float64)
        feet = graph.feet
        self.contacts = np.ascontiguousarray(feet.contacts, dtype=np.bool_)
        self.n_legs = int(self.contacts.shape[1])
        self.feet = FootLock(sk, feet.knee_range, graph.fps)  # its chains and limits; its state is unused
        # the joints of each layer's blend frames that a row's slot keeps (slot_offset)
        self.slot_joints = [
            np.arange(self.n_joints) if li == self.root else self.layer_joints[li, : self.layer_size[li]]
            for li in range(n_layers)
        ]
        self.all_joints = np.arange(self.n_joints, dtype=np.int64)
        self.kernel = KernelTables(**{name: getattr(self, name) for name in KernelTables._fields})  # same names
        lock = self.feet
        self.foot = FootTables(contacts=self.contacts, **{name: getattr(lock, name) for name in FootTables._fields[1:]})

    def filled_clips(self) -> np.ndarray:
        """The clips whose rhythm rows are written."""
        return np.flatnonzero(self._filled)

    def fill(self, clips: Iterable[int]) -> None:
        """Write the heading, layer-root rotations and period of those of ``clips`` not written
        yet: the kernels read only clips a track plays or blends, which the Python side names
        (``Track.clip``, ``Track.blend``) as it sets them, so start-up computes no clip it does not show."""
        for clip in clips:
            if self._filled[clip]:
                continue
            r, start, end = self._rhythms[clip], self.clip_start[clip], self.clip_start[clip + 1]
            self.heading[start:end] = r.heading
            for li, joint in enumerate(self.root_joint):
                self.root_world[start:end, li] = r.world_quats(int(joint))
            self.period[clip] = np.nan if r.period is None else r.period
            self._filled[clip] = True
