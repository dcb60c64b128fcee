"""Transition frames, made on demand and kept (thesis 4.2.3.2: the graph stores no transition
frames). A blend whose lead (blend_length) starts before the destination clip does holds the
destination's first frame until the clip begins, while the source's weight is high.

A rigid move of a whole blend equals the blend of the moved clips, so one cached copy,
in the source clip's own frame, serves every alignment the body has reached."""

from __future__ import annotations

import functools
from collections import OrderedDict

import numpy as np

from mlmg.graph.multilayer import MultiLayerGraph
from mlmg.runtime.blend import align_root, blend_poses, inertialize_poses

BLEND_CACHE_SIZE = 512  # transitions whose blended frames are kept


class TransitionFrames:
    """The blended frames of transitions, least recently used dropped past ``size``."""

    def __init__(self, graph: MultiLayerGraph, blending: str, halflife: float, size: int = BLEND_CACHE_SIZE):
        self.graph = graph
        if blending == "inertialize":
            self.make = functools.partial(inertialize_poses, dt=1.0 / graph.fps, halflife=halflife)
        else:
            self.make = blend_poses
        self.size = size
        self._kept: OrderedDict[tuple[int, int, int, int], tuple[np.ndarray, np.ndarray]] = OrderedDict()

    def get(self, li: int, e: int, offset: int = 0, frames: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Rotations and translations (n, J, ...) of transition ``e`` of layer ``li`` blended over
        ``frames`` frames (n; 0: one window), started ``offset`` frames before its stored frames,
        with its alignment."""
        k = frames or self.graph.window
        key = (li, e, offset, k)
        cached = self._kept.get(key)
        if cached is not None:
            self._kept.move_to_end(key)
            return cached
        graph = self.graph
        t = graph.layers[li].graph.transitions
        a, b = graph.clips[int(t.src_clip[e])], graph.clips[int(t.dst_clip[e])]
        i, j = int(t.src_frame[e]) + offset, int(t.dst_frame[e]) + offset
        src_r, src_t = a.rotations[i : i + k], a.translations[i : i + k]
        at = np.maximum(np.arange(j, j + k), 0)  # a lead before the destination's first frame holds it
        dst_r, dst_t = b.rotations[at], b.translations[at]
        whole_body = li == graph.root_layer
        if whole_body:
            dst_r, dst_t = align_root(graph.skeleton, dst_r, dst_t, t.theta[e], t.x0[e], t.z0[e], graph.aligned_joints)
        made = self.make(graph.skeleton, src_r, src_t, dst_r, dst_t, world_pelvis=whole_body)
        self._kept[key] = made
        if len(self._kept) > self.size:
            self._kept.popitem(last=False)
        return made
