"""What the controller reads every frame about a graph, made once per graph (per clip lazily)
and shared by every controller playing it: each layer's joints, root joint, attachment chain,
point-cloud weights and clip ends; each clip's rhythm (heading, world rotations, period) and
point clouds; the local searches. Clips' and layers' parts are made on their first use: a large
library's start-up does not pay for the clips and layers its first frames never touch."""

from __future__ import annotations

from dataclasses import dataclass
from weakref import WeakKeyDictionary

import numpy as np

from mlmg.graph.multilayer import MultiLayerGraph
from mlmg.motion.clip import cloud_mask, layer_points
from mlmg.motion.skeleton import Layer, forward_kinematics
from mlmg.runtime.controller.basin import Basins
from mlmg.runtime.controller.blend_length import BlendLengths
from mlmg.runtime.controller.tables import GraphTables
from mlmg.runtime.lazy import LazyList
from mlmg.runtime.search import LayerSearch
from mlmg.runtime.splice import ClipRhythm


@dataclass(frozen=True, eq=False)
class LayerRig:
    """One layer's fixed facts, as the per-frame code needs them."""

    layer: Layer
    joints: np.ndarray  # the layer's joints, as an index array
    root_joint: int
    attach_chain: tuple[int, ...]  # the skeleton root down to the joint the layer hangs from
    cloud_weights: np.ndarray  # the layer's distance weights of its point-cloud joints
    last_node: np.ndarray  # per clip: the frame of its last node in this layer's graph


class GraphFeatures:
    """Made once per graph by :meth:`of`; holds no reference to the graph itself, so the cache
    lets a graph go when nothing else uses it."""

    _cache: WeakKeyDictionary[MultiLayerGraph, GraphFeatures] = WeakKeyDictionary()

    def __init__(self, graph: MultiLayerGraph):
        sk = graph.skeleton
        self.skeleton = sk
        roots = [sk.index(lg.layer.root) for lg in graph.layers]
        clips, layers, fps = list(graph.clips), list(graph.layers), graph.fps
        self.clips = clips
        self.rhythms = LazyList(len(clips), lambda c: ClipRhythm(clips[c], roots))
        self.searches = LazyList(len(layers), lambda li: LayerSearch(layers[li].graph, fps, level=layers[li].level))
        n_frames = np.array([clip.n_frames for clip in graph.clips])
        self.layers: list[LayerRig] = []
        for lg in graph.layers:
            root_joint = sk.index(lg.layer.root)
            attach = int(sk.parents[root_joint])
            g = lg.graph
            last = n_frames - 1
            ends = np.flatnonzero(np.append(g.node_clip[1:] != g.node_clip[:-1], True)) if g.n_nodes else []
            last[g.node_clip[ends]] = g.node_frame[ends]
            rig = LayerRig(
                layer=lg.layer,
                joints=np.asarray(lg.layer.joints),
                root_joint=root_joint,
                attach_chain=tuple(sk.ancestors(attach)) if attach >= 0 else (),
                cloud_weights=lg.weights[cloud_mask(sk, lg.layer)],
                last_node=last,
            )
            self.layers.append(rig)
        self._clouds: dict[tuple[int, int], np.ndarray] = {}
        self._tables: GraphTables | None = None
        weights = [rig.cloud_weights for rig in self.layers]
        transitions = [lg.graph.transitions for lg in graph.layers]
        thresholds = [lg.threshold for lg in graph.layers]
        self.basins = Basins(self.cloud, weights, transitions, thresholds, graph.window, graph.root_layer)
        rough = [
            lg.connectivity.rough_mask(t) if lg.connectivity else np.zeros(t.size, dtype=bool)
            for lg, t in zip(layers, transitions, strict=True)
        ]
        self.blend_lengths = BlendLengths(
            self.cloud, weights, transitions, graph.feet, fps, graph.window, graph.root_layer, rough
        )

    @classmethod
    def of(cls, graph: MultiLayerGraph) -> GraphFeatures:
        """The features of ``graph``, made on first use and kept while the graph lives."""
        features = cls._cache.get(graph)
        if features is None:
            features = cls._cache[graph] = cls(graph)
        return features

    def tables(self, graph: MultiLayerGraph) -> GraphTables:
        """The graph as the stepping kernels read it (``graph`` must be the one these features
        are of), made on first use."""
        if self._tables is None:
            self._tables = GraphTables(graph, self)
        return self._tables

    def last_node_frame(self, li: int, clip: int) -> int:
        """The frame of ``clip``'s last node in layer ``li``'s graph (its last frame if none)."""
        return int(self.layers[li].last_node[clip])

    def cloud(self, li: int, clip: int) -> np.ndarray:
        """Layer ``li``'s point cloud (F, L, 3) over ``clip``, made on first use."""
        key = (li, clip)
        if key not in self._clouds:
            c, layer = self.clips[clip], self.layers[li].layer
            world_rot, world_pos = forward_kinematics(self.skeleton, c.rotations, c.translations, only=layer.joints)
            self._clouds[key] = layer_points(world_rot, world_pos, self.skeleton, layer)
        return self._clouds[key]

    def window_rms(self, li: int, clip: int, frame: int, other: int, frames: np.ndarray, k: int) -> np.ndarray:
        """The RMS point error (layer ``li``'s cloud, its weights, no alignment: a part's cloud is in
        its own frame) between the k frames of ``clip`` from ``frame`` and those of ``other`` from
        each of ``frames``; all windows must lie inside their clips."""
        a, b = self.cloud(li, clip)[frame : frame + k], self.cloud(li, other)
        w = self.layers[li].cloud_weights
        windows = b[np.asarray(frames)[:, None] + np.arange(k)]  # (n, k, L, 3)
        sq = np.einsum("nfj,j->n", np.square(windows - a).sum(axis=-1), w)
        return np.sqrt(sq / (k * w.sum()))
