"""Nodes and edges from a layer's transitions, pruned to the largest strongly connected component
so that no walk runs into a dead end."""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from mlmg.graph.motion_graph import GraphStats, MotionGraph
from mlmg.graph.transitions import TransitionTable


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
