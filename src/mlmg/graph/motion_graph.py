"""One layer's motion graph: nodes where transitions leave or land, playback and transition edges
(kept to the largest strongly connected component by :mod:`mlmg.construct.prune`).

Playback edges are implicit: consecutive nodes of one clip are joined by the frames between them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mlmg.graph.transitions import TransitionTable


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
    _out: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)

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

    def out_csr(self) -> tuple[np.ndarray, np.ndarray]:
        """(ptr, order): the transitions leaving node n are ``order[ptr[n]:ptr[n + 1]]``. Two
        arrays made once (transitions are stored sorted by source, so this is one pass)."""
        if self._out is None:
            src = self.trans_src
            in_order = src.size < 2 or bool(np.all(src[1:] >= src[:-1]))  # as stored: no sort needed
            order = np.arange(src.size) if in_order else np.argsort(src, kind="stable")
            ptr = np.concatenate([[0], np.cumsum(np.bincount(src, minlength=self.n_nodes))])
            self._out = (ptr, order)
        return self._out

    def out_transitions(self, node: int) -> np.ndarray:
        """Indices of the transitions leaving ``node``."""
        ptr, order = self.out_csr()
        return order[ptr[node] : ptr[node + 1]]

    def node_at_or_after(self, clip: int, frame: int) -> int:
        """The first node of ``clip`` at or after ``frame`` (-1 if none)."""
        lo = np.searchsorted(self.node_clip, clip, side="left")
        hi = np.searchsorted(self.node_clip, clip, side="right")
        k = lo + np.searchsorted(self.node_frame[lo:hi], frame, side="left")
        return int(k) if k < hi else -1
