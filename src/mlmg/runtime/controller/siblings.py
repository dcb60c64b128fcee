"""Parts side by side asked in one frame (Motion Script's ``WALK with Left-Arm WAVE, Right-Arm
CALL``): one clip each, chosen together.

A part alone takes the candidate that fits its parent's motion best by OMS (``requests._fitting``,
thesis 5.2). Siblings weigh that and how they fit each other. Their layers share no joint, so no
table compares their motions directly; what the graph does have is each layer's OMS over the
whole library. The clip ``a`` that the left arm plays was captured with a right arm of its own, so
the right arm fits it as far as the clip it plays, ``b``, moves its right arm as ``a`` did:
``oms_right[a, b]``, and alike ``oms_left[a, b]`` from the right arm's side. A pair's cost is

    sum_i oms_i[parent_i, c_i] + sum_{i < j} (oms_i[c_i, c_j] + oms_j[c_i, c_j]) / 2

(``parent_i`` the clip part i's parent is heading for; each pair's term is a mean, so it weighs
as one fit does). The same clip on both arms pays each table's own OMS of that clip, low but not
0: two different clips that move alike can cost less. Ties go to the combination nearest by the
parts' global paths from what each shows now, then to the first.
"""

from __future__ import annotations

import itertools

import numpy as np

from mlmg.runtime.controller.state import State

MAX_COMBINATIONS = 65_536  # weighed at most: each part keeps its best-fitting candidates to stay within
TIE = 1e-9  # costs this close are equal (as requests._fitting's)


def choose(state: State, usable: dict[int, np.ndarray]) -> dict[int, np.ndarray]:
    """One clip per layer of ``usable`` (each layer's candidate clips, none empty), chosen together
    by the cost above; each returned as a one-clip array."""
    layers = list(usable)
    n = len(layers)
    tables = [state.graph.layers[li].oms for li in layers]
    keep = max(1, int(MAX_COMBINATIONS ** (1.0 / n)))
    candidates: list[np.ndarray] = []
    total = np.zeros(())
    distance = np.zeros(())
    for i, (li, table) in enumerate(zip(layers, tables, strict=True)):
        lg = state.graph.layers[li]
        fit = table[state.destination(lg.parent), usable[li]]
        order = np.argsort(fit, kind="stable")[:keep]
        clips = usable[li][order]
        candidates.append(clips)
        total = total + _along(fit[order], i, n)
        distance = distance + _along(lg.level.dist[state.effective(li)[0], clips], i, n)
    for i, j in itertools.combinations(range(n), 2):
        pair = np.ix_(candidates[i], candidates[j])
        total = total + _across(0.5 * (tables[i][pair] + tables[j][pair]), i, j, n)
    grid = tuple(c.size for c in candidates)
    total, distance = np.broadcast_to(total, grid).ravel(), np.broadcast_to(distance, grid).ravel()
    tied = np.flatnonzero(total <= total.min() + TIE)
    best = np.unravel_index(tied[np.argmin(distance[tied])], grid)
    return {li: candidates[i][best[i] : best[i] + 1] for i, li in enumerate(layers)}


def _along(values: np.ndarray, axis: int, n: int) -> np.ndarray:
    """A part's values on its own axis of the n-part grid."""
    shape = [1] * n
    shape[axis] = values.size
    return values.reshape(shape)


def _across(values: np.ndarray, i: int, j: int, n: int) -> np.ndarray:
    """A pair's (i, j) table on axes i and j of the n-part grid."""
    shape = [1] * n
    shape[i], shape[j] = values.shape
    return values.reshape(shape)
