"""Transitions from distance minima: the threshold, both directions (thesis eq. 3.3), the cost
t = 1 - exp(-s / sigma) (thesis eq. 3.5), and the config's allowed/forbidden groups.

Alignments follow :mod:`mlmg.motion.alignment`: a transition's maps its destination onto its source.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np

from mlmg.errors import BuildError
from mlmg.graph.transitions import TransitionTable
from mlmg.motion.alignment import inverse_alignment

# A bridge (a transition above the layer's threshold that joins a group the threshold leaves
# out) costs this much more than eq. 3.5 says: more than any four ordinary transitions together
# (each costs < 1), so a search takes one only when no ordinary way is near.
BRIDGE_PENALTY = 4.0


def pick_threshold(
    quantile_of_minima: Callable[[float], float], threshold: float | None, quantile: float | None
) -> float:
    """The RMS threshold: given, or a quantile of all local minima (default quantile 0.05)."""
    if threshold is not None:
        return float(threshold)
    return float(quantile_of_minima(0.05 if quantile is None else quantile))


@dataclass
class Candidates:
    """A layer's candidate window pairs, one row per unordered pair as the scan gives them, in
    the project's clip indices, with what the config's rules say about each.

    ``(theta, x0, z0)`` maps window (clip_b, frame_b) onto (clip_a, frame_a). ``forward`` and
    ``backward`` say whether the rules allow a -> b and b -> a; ``rule_limit`` is the RMS bound
    a ``threshold`` rule sets for the pair (NaN where none does: the layer's threshold holds).
    """

    clip_a: np.ndarray
    frame_a: np.ndarray
    clip_b: np.ndarray
    frame_b: np.ndarray
    rms: np.ndarray
    theta: np.ndarray
    x0: np.ndarray
    z0: np.ndarray
    forward: np.ndarray
    backward: np.ndarray
    rule_limit: np.ndarray

    @classmethod
    def from_pairs(
        cls,
        clip_a: np.ndarray,
        frame_a: np.ndarray,
        clip_b: np.ndarray,
        frame_b: np.ndarray,
        rms: np.ndarray,
        theta: np.ndarray,
        x0: np.ndarray,
        z0: np.ndarray,
        *,
        allowed: np.ndarray,
        rule_limit: np.ndarray | None = None,
        direction: np.ndarray | None = None,
    ) -> Candidates:
        """``allowed`` and ``rule_limit`` are clips x clips (the config's rules for this layer);
        ``direction`` (the scan's, FORWARD = 1 | BACKWARD = 2 per pair) keeps only the directions
        within the transition budget. Distances and alignments are kept to float32 precision
        (what the scan's GEMM gives, and what the file stores), so thresholds chosen among the
        distances hold for the stored transitions too."""
        limit = np.full(clip_a.size, np.nan) if rule_limit is None else rule_limit[clip_a, clip_b]
        forward, backward = allowed[clip_a, clip_b], allowed[clip_b, clip_a]
        if direction is not None:
            forward = forward & ((direction & 1) > 0)
            backward = backward & ((direction & 2) > 0)
        return cls(
            clip_a, frame_a, clip_b, frame_b, _single(rms), _single(theta), _single(x0), _single(z0),
            forward=forward, backward=backward, rule_limit=limit,
        )  # fmt: skip

    @property
    def size(self) -> int:
        return int(self.rms.size)

    @property
    def free(self) -> np.ndarray:
        """Pairs no ``threshold`` rule bounds: the layer's own threshold decides them."""
        return np.isnan(self.rule_limit)

    def subset(self, mask: np.ndarray) -> Candidates:
        return Candidates(**{f.name: getattr(self, f.name)[mask] for f in fields(self)})

    def accepted(self, threshold: float) -> np.ndarray:
        """Pairs under their bound: a rule's where one applies, else ``threshold``."""
        return self.rms <= np.where(self.free, threshold, self.rule_limit)

    def directed(self, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(src clip, src frame, dst clip, dst frame) of the transitions the pairs in ``mask`` give."""
        f, b = mask & self.forward, mask & self.backward
        return (
            np.concatenate([self.clip_a[f], self.clip_b[b]]),
            np.concatenate([self.frame_a[f], self.frame_b[b]]),
            np.concatenate([self.clip_b[f], self.clip_a[b]]),
            np.concatenate([self.frame_b[f], self.frame_a[b]]),
        )

    def table(self, mask: np.ndarray, sigma: float, penalty: float = 0.0) -> TransitionTable:
        """The pairs in ``mask`` as transitions in both directions (where the rules allow), cost
        ``penalty + 1 - exp(-s / sigma)``. A -> B keeps the pair's alignment, B -> A its inverse."""
        f, b = mask & self.forward, mask & self.backward
        inv = inverse_alignment(self.theta[b], self.x0[b], self.z0[b])
        src_clip, src_frame, dst_clip, dst_frame = self.directed(mask)
        rms = np.concatenate([self.rms[f], self.rms[b]])
        return TransitionTable(
            src_clip=src_clip.astype(np.int32),
            src_frame=src_frame.astype(np.int32),
            dst_clip=dst_clip.astype(np.int32),
            dst_frame=dst_frame.astype(np.int32),
            rms=rms,
            theta=_single(np.concatenate([self.theta[f], inv[0]])),  # an inverse: rounded again
            x0=_single(np.concatenate([self.x0[f], inv[1]])),
            z0=_single(np.concatenate([self.z0[f], inv[2]])),
            cost=penalty + 1.0 - np.exp(-rms / sigma),
        )


def _single(values: np.ndarray) -> np.ndarray:
    """float64 values rounded to float32 precision."""
    return values.astype(np.float32).astype(np.float64)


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
    cands = Candidates.from_pairs(
        clip_a, frame_a, clip_b, frame_b, rms, theta, x0, z0, allowed=allowed, rule_limit=pair_threshold,
        direction=direction,
    )
    keep = cands.accepted(threshold) & in_layer[clip_a] & in_layer[clip_b]
    check_some_transition(keep & (cands.forward | cands.backward), threshold, layer, quantile_of_minima)
    return sorted_table(cands.table(keep, threshold))


def check_some_transition(
    kept: np.ndarray, threshold: float, layer: str, quantile_of_minima: Callable[[float], float]
) -> None:
    """A BuildError with the minima's quantiles as a hint when a threshold keeps nothing."""
    if kept.any():
        return
    q = [quantile_of_minima(x) for x in (0.0, 0.02, 0.05, 0.1)]
    hint = (
        f"; the smallest local minimum is {q[0]:.3g}, the 2/5/10 % quantiles are "
        f"{q[1]:.3g}/{q[2]:.3g}/{q[3]:.3g}: try threshold = {q[2]:.3g} (or threshold_quantile = 0.05)"
    )
    raise BuildError(f"layer {layer!r}: threshold {threshold:.3g} leaves no transition{hint}")


def sorted_table(table: TransitionTable) -> TransitionTable:
    """Transitions ordered by where they leave (clip, then frame), as the graph expects."""
    return table.subset(np.lexsort((table.src_frame, table.src_clip)))
