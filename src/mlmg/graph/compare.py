"""Two graphs of one library built at different frame rates, compared by the seconds their
transitions happen at (what "the same graph up to resampling" means, and how it is checked)."""

from __future__ import annotations

import numpy as np

from mlmg.graph.multilayer import LayerGraph, MultiLayerGraph


def blend_times(graph: MultiLayerGraph, lg: LayerGraph) -> np.ndarray:
    """(src clip, src time, dst clip, dst time) of each transition, times at the middle of its
    window: a window of k frames spans (k - 1) / fps seconds, 0.300 s at 30 fps and 0.325 s at
    120, so window starts differ by 0.0125 s for the same moment while middles agree."""
    t = lg.graph.transitions
    mid = (graph.window - 1) / 2
    return np.stack([t.src_clip, (t.src_frame + mid) / graph.fps, t.dst_clip, (t.dst_frame + mid) / graph.fps], 1)


def share_matched(a: np.ndarray, b: np.ndarray, tol: float) -> float:
    """Share of the transitions in ``a`` that ``b`` has too: same clips, both times within ``tol``."""
    if a.shape[0] == 0:
        return 1.0
    n_clips = int(max(a[:, [0, 2]].max(), b[:, [0, 2]].max(initial=0))) + 1
    key_b = (b[:, 0] * n_clips + b[:, 2]) * 1e6 + b[:, 1]
    order = np.argsort(key_b)
    key_b, dst_b = key_b[order], b[order, 3]
    key_a = (a[:, 0] * n_clips + a[:, 2]) * 1e6 + a[:, 1]
    lo = np.searchsorted(key_b, key_a - tol, side="left")
    hi = np.searchsorted(key_b, key_a + tol, side="right")
    found = [np.any(np.abs(dst_b[i:j] - d) <= tol) for i, j, d in zip(lo, hi, a[:, 3], strict=True)]
    return float(np.mean(found))
