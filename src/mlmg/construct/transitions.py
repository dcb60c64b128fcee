"""Transitions from distance minima: the threshold, both directions (thesis eq. 3.3), the cost
t = 1 - exp(-s / sigma) (thesis eq. 3.5), and the config's allowed/forbidden groups.

Alignments follow :mod:`mlmg.motion.alignment`: a transition's maps its destination onto its source.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from mlmg.errors import BuildError
from mlmg.graph.transitions import TransitionTable
from mlmg.motion.alignment import inverse_alignment


def pick_threshold(
    quantile_of_minima: Callable[[float], float], threshold: float | None, quantile: float | None
) -> float:
    """The RMS threshold: given, or a quantile of all local minima (default quantile 0.05)."""
    if threshold is not None:
        return float(threshold)
    return float(quantile_of_minima(0.05 if quantile is None else quantile))


def make_transitions(
    clip_a: np.ndarray,
    frame_a: np.ndarray,
    clip_b: np.ndarray,
    frame_b: np.ndarray,
    rms: np.ndarray,
    theta: np.ndarray,
    x0: np.ndarray,
    z0: np.ndarray,
    *,
    threshold: float,
    allowed: np.ndarray,
    pair_threshold: np.ndarray | None = None,
    members: np.ndarray,
    layer: str,
    quantile_of_minima: Callable[[float], float],
    direction: np.ndarray | None = None,
) -> TransitionTable:
    """Accepted window pairs as transitions in both directions.

    A pair (A, i) ~ (B, j) whose alignment maps B onto A gives A->B with that alignment and
    B->A with its inverse. ``allowed`` is the clips x clips matrix of the config's rules and
    ``members`` the clips that take part in this layer. ``pair_threshold`` (clips x clips)
    overrides the threshold for some pairs; the cost's sigma stays ``threshold``.
    ``direction`` (the scan's, FORWARD = 1 | BACKWARD = 2 per pair) keeps only the directions
    within the transition budget.
    """
    in_layer = np.zeros(allowed.shape[0], dtype=bool)
    in_layer[members] = True
    limit = threshold if pair_threshold is None else pair_threshold[clip_a, clip_b]
    keep = (rms <= limit) & in_layer[clip_a] & in_layer[clip_b]
    forward = keep & allowed[clip_a, clip_b]
    backward = keep & allowed[clip_b, clip_a]
    if direction is not None:
        forward &= (direction & 1) > 0
        backward &= (direction & 2) > 0
    if not (forward.any() or backward.any()):
        q = [quantile_of_minima(x) for x in (0.0, 0.02, 0.05, 0.1)]
        hint = (
            f"; the smallest local minimum is {q[0]:.3g}, the 2/5/10 % quantiles are "
            f"{q[1]:.3g}/{q[2]:.3g}/{q[3]:.3g}: try threshold = {q[2]:.3g} (or threshold_quantile = 0.05)"
        )
        raise BuildError(f"layer {layer!r}: threshold {threshold:.3g} leaves no transition{hint}")
    inv = inverse_alignment(theta[backward], x0[backward], z0[backward])
    table = TransitionTable(
        src_clip=np.concatenate([clip_a[forward], clip_b[backward]]).astype(np.int32),
        src_frame=np.concatenate([frame_a[forward], frame_b[backward]]).astype(np.int32),
        dst_clip=np.concatenate([clip_b[forward], clip_a[backward]]).astype(np.int32),
        dst_frame=np.concatenate([frame_b[forward], frame_a[backward]]).astype(np.int32),
        rms=np.concatenate([rms[forward], rms[backward]]).astype(np.float64),
        theta=np.concatenate([theta[forward], inv[0]]).astype(np.float64),
        x0=np.concatenate([x0[forward], inv[1]]).astype(np.float64),
        z0=np.concatenate([z0[forward], inv[2]]).astype(np.float64),
        cost=np.zeros(0),
    )
    table.cost = 1.0 - np.exp(-table.rms / threshold)
    order = np.lexsort((table.src_frame, table.src_clip))
    return table.subset(order)
