"""One layer's motion graph: nodes where transitions leave or land, playback and transition edges,
pruned to the largest strongly connected component so that no walk runs into a dead end.

Playback edges are implicit: consecutive nodes of one clip are joined by the frames between them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from mlmg.build.transitions import TransitionTable


@dataclass
class GraphStats:
    """Sizes before and after pruning, for `mlmg info` and the build report."""

    nodes: int
    playback_edges: int
    transition_edges: int
    clips: int
    coverage: np.ndarray  # per clip: share of its frames on the kept graph

    def as_dict(self) -> dict:
        return {
            "nodes": self.nodes,
            "playback_edges": self.playback_edges,
            "transition_edges": self.transition_edges,
            "clips": self.clips,
            "coverage": [round(float(c), 4) for c in self.coverage],
        }


@dataclass
class MotionGraph:
    """A layer's graph over the clips of the project (clip indices are the project's).

    ``node_clip``/``node_frame`` are sorted by clip then frame. Transition ``e`` leaves node
    ``trans_src[e]`` (its first blended frame is that node's frame) and lands on node
    ``trans_dst[e]`` (the destination frame after the blend, ``dst_frame + window``).
    """

    layer: str
    window: int
    clip_lengths: np.ndarray
    node_clip: np.ndarray
    node_frame: np.ndarray
    transitions: TransitionTable
    trans_src: np.ndarray
    trans_dst: np.ndarray
    before: GraphStats
    after: GraphStats
    _out: list[np.ndarray] | None = field(default=None, repr=False)

    @property
    def n_nodes(self) -> int:
        return int(self.node_clip.size)

    def clips_present(self) -> np.ndarray:
        return np.unique(self.node_clip)

    def next_node(self, node: int) -> int:
        """The next node of the same clip (the playback edge), or -1 at the clip's last node."""
        nxt = node + 1
        if nxt < self.n_nodes and self.node_clip[nxt] == self.node_clip[node]:
            return nxt
        return -1

    def out_transitions(self, node: int) -> np.ndarray:
        """Indices of the transitions leaving ``node``."""
        if self._out is None:
            order = np.argsort(self.trans_src, kind="stable")
            bounds = np.searchsorted(self.trans_src[order], np.arange(self.n_nodes + 1))
            self._out = [order[bounds[n] : bounds[n + 1]] for n in range(self.n_nodes)]
        return self._out[node]

    def node_at_or_after(self, clip: int, frame: int) -> int:
        """The first node of ``clip`` at or after ``frame`` (-1 if none)."""
        lo = np.searchsorted(self.node_clip, clip, side="left")
        hi = np.searchsorted(self.node_clip, clip, side="right")
        k = lo + np.searchsorted(self.node_frame[lo:hi], frame, side="left")
        return int(k) if k < hi else -1


def _stats(node_clip: np.ndarray, node_frame: np.ndarray, n_trans: int, lengths: np.ndarray) -> GraphStats:
    coverage = np.zeros(lengths.size)
    playback = 0
    for c in np.unique(node_clip):
        frames = node_frame[node_clip == c]
        playback += frames.size - 1
        coverage[c] = (frames.max() - frames.min() + 1) / lengths[c]
    return GraphStats(
        nodes=int(node_clip.size),
        playback_edges=int(playback),
        transition_edges=int(n_trans),
        clips=int(np.unique(node_clip).size),
        coverage=coverage,
    )


def build_graph(layer: str, transitions: TransitionTable, clip_lengths: np.ndarray, window: int) -> MotionGraph:
    """Nodes and edges from a transition table, then the largest strongly connected component."""
    lengths = np.asarray(clip_lengths, dtype=np.int64)
    land_frame = transitions.dst_frame + window
    keys = np.concatenate(
        [
            transitions.src_clip.astype(np.int64) * (1 << 32) + transitions.src_frame,
            transitions.dst_clip.astype(np.int64) * (1 << 32) + land_frame,
        ]
    )
    nodes, inverse = np.unique(keys, return_inverse=True)
    node_clip = (nodes >> 32).astype(np.int32)
    node_frame = (nodes & 0xFFFFFFFF).astype(np.int32)
    n_t = transitions.size
    src, dst = inverse[:n_t], inverse[n_t:]
    before = _stats(node_clip, node_frame, n_t, lengths)

    same_clip_next = np.flatnonzero(node_clip[1:] == node_clip[:-1])
    rows = np.concatenate([src, same_clip_next])
    cols = np.concatenate([dst, same_clip_next + 1])
    n = node_clip.size
    adjacency = coo_matrix((np.ones(rows.size), (rows, cols)), shape=(n, n)).tocsr()
    _, labels = connected_components(adjacency, directed=True, connection="strong")
    largest = np.bincount(labels).argmax()
    keep = labels == largest
    renumber = np.cumsum(keep) - 1
    edge_keep = keep[src] & keep[dst]
    kept = transitions.subset(edge_keep)
    graph = MotionGraph(
        layer=layer,
        window=window,
        clip_lengths=lengths,
        node_clip=node_clip[keep],
        node_frame=node_frame[keep],
        transitions=kept,
        trans_src=renumber[src[edge_keep]].astype(np.int32),
        trans_dst=renumber[dst[edge_keep]].astype(np.int32),
        before=before,
        after=_stats(node_clip[keep], node_frame[keep], int(edge_keep.sum()), lengths),
    )
    return graph
