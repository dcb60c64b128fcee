"""Nodes and edges from a layer's transitions, pruned to the largest strongly connected component
so that no walk runs into a dead end."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from mlmg.graph.motion_graph import GraphStats, MotionGraph
from mlmg.graph.transitions import TransitionTable


@dataclass
class Components:
    """The node graph of a set of transitions and its strongly connected components.

    Nodes are the frames where a transition leaves (``src_frame``) or lands (``dst_frame +
    window``), sorted by clip then frame; consecutive nodes of a clip are joined by playback.
    ``largest`` is the component holding the most clips (then the most frames, then the most
    nodes): the part of the graph that keeps the most of the library. A component's frames are
    the ones it can play: per clip it holds, from its first node to its last (every node between
    is in it too: playback reaches them from the first, and they reach the last). Counting the
    held clips' whole lengths instead let a loop of a second stand for a three-minute take.
    """

    node_clip: np.ndarray
    node_frame: np.ndarray
    labels: np.ndarray
    src: np.ndarray  # node each transition leaves
    dst: np.ndarray  # node each transition lands on
    clips: np.ndarray  # per component: how many clips it holds
    frames: np.ndarray  # per component: the frames it plays of those clips
    largest: int

    def clips_of(self, label: int) -> np.ndarray:
        return np.unique(self.node_clip[self.labels == label])

    def held(self) -> np.ndarray:
        """The clips the largest component holds."""
        return self.clips_of(self.largest)


def node_graph(
    src_clip: np.ndarray, src_frame: np.ndarray, dst_clip: np.ndarray, dst_frame: np.ndarray, window: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Nodes (clip, frame, sorted) where transitions leave or land, and each transition's two nodes."""
    keys = np.concatenate(
        [
            src_clip.astype(np.int64) * (1 << 32) + src_frame,
            dst_clip.astype(np.int64) * (1 << 32) + dst_frame + window,
        ]
    )
    nodes, inverse = np.unique(keys, return_inverse=True)
    n_t = src_clip.size
    return (nodes >> 32).astype(np.int32), (nodes & 0xFFFFFFFF).astype(np.int32), inverse[:n_t], inverse[n_t:]


def components_of(node_clip: np.ndarray, node_frame: np.ndarray, src: np.ndarray, dst: np.ndarray) -> Components:
    """Strongly connected components (scipy's, Tarjan-style) of nodes joined by the transitions
    ``src -> dst`` and by playback. Nodes no transition touches only relay playback, so a fixed
    node set can serve every subset of its transitions."""
    n = node_clip.size
    if n == 0:
        empty = np.zeros(0, dtype=np.int64)
        return Components(node_clip, node_frame, empty, src, dst, empty, empty.astype(np.float64), -1)
    same_clip_next = np.flatnonzero(node_clip[1:] == node_clip[:-1])
    rows = np.concatenate([src, same_clip_next])
    cols = np.concatenate([dst, same_clip_next + 1])
    adjacency = csr_matrix((np.ones(rows.size, dtype=np.float32), (rows, cols)), shape=(n, n))
    n_labels, labels = connected_components(adjacency, directed=True, connection="strong")
    # per component: the clips held and the frames played of each, from the (label, clip) runs of
    # nodes (a stable sort keeps each run in frame order: its ends are its first and last frame)
    key = labels.astype(np.int64) * (1 << 32) + node_clip
    order = np.argsort(key, kind="stable")
    run_start = np.flatnonzero(np.concatenate([[True], key[order][1:] != key[order][:-1]]))
    run_end = np.concatenate([run_start[1:], [n]]) - 1
    pair_label = labels[order[run_start]]
    clips = np.bincount(pair_label, minlength=n_labels)
    span = node_frame[order[run_end]].astype(np.float64) - node_frame[order[run_start]] + 1
    frames = np.bincount(pair_label, weights=span, minlength=n_labels)
    size = np.bincount(labels, minlength=n_labels)
    largest = int(np.lexsort((size, frames, clips))[-1])
    return Components(node_clip, node_frame, labels, src, dst, clips, frames, largest)


def strong_components(
    src_clip: np.ndarray,
    src_frame: np.ndarray,
    dst_clip: np.ndarray,
    dst_frame: np.ndarray,
    window: int,
) -> Components:
    """The node graph of a set of transitions and its strongly connected components."""
    return components_of(*node_graph(src_clip, src_frame, dst_clip, dst_frame, window))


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
    t = transitions
    comp = strong_components(t.src_clip, t.src_frame, t.dst_clip, t.dst_frame, window)
    before = _stats(comp.node_clip, comp.node_frame, t.size, lengths)
    keep = comp.labels == comp.largest
    renumber = np.cumsum(keep) - 1
    edge_keep = keep[comp.src] & keep[comp.dst]
    return MotionGraph(
        layer=layer,
        window=window,
        clip_lengths=lengths,
        node_clip=comp.node_clip[keep],
        node_frame=comp.node_frame[keep],
        transitions=t.subset(edge_keep),
        trans_src=renumber[comp.src[edge_keep]].astype(np.int32),
        trans_dst=renumber[comp.dst[edge_keep]].astype(np.int32),
        before=before,
        after=_stats(comp.node_clip[keep], comp.node_frame[keep], int(edge_keep.sum()), lengths),
    )
