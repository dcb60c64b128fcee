"""What a threshold covers, on any library (docs/architecture.md, Connectivity): a layer's strongly
connected components at any threshold (what :mod:`.threshold` bisects over), the coverage curve,
bridges for the groups the threshold still leaves out, and why a clip is lost (the record kept in
the graph is :mod:`mlmg.graph.connectivity`). Pairs a hand-written ``threshold`` rule bounds
keep the rule's bound throughout (the rules win); forbidden directions never appear.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mlmg.construct.candidates import Candidates
from mlmg.construct.prune import Components, components_of
from mlmg.graph.connectivity import Bridge, LostClip

CURVE_POINTS = 8  # thresholds probed for `mlmg plot connectivity`, evenly in value and again in rank
REFINE_PROBES = 48  # more probes, at most, to find the exact threshold that would keep each lost clip


@dataclass
class Layout:
    """The layer's clips: project indices of its members and every clip's length in frames."""

    members: np.ndarray
    lengths: np.ndarray
    window: int

    @property
    def n_frames(self) -> float:
        return float(self.lengths[self.members].sum())


class Connector:
    """Strong components of a layer's candidates at any threshold.

    The nodes of every candidate transition are made once (a node no transition in force
    touches only relays playback). Transitions are laid out with the rule-bound pairs first and
    the free pairs cheapest first, so the transitions of "the m cheapest free pairs" are a
    prefix: a probe slices instead of masking. Probes by count are cached.
    """

    def __init__(self, cands: Candidates, layout: Layout):
        self.cands = cands
        self.layout = layout
        free = np.flatnonzero(cands.free)
        self.order = free[np.argsort(cands.rms[free], kind="stable")]  # free pairs, cheapest first
        self.sorted_rms = cands.rms[self.order]
        self.ruled = ~cands.free & cands.accepted(0.0)  # pairs under their rule's own bound
        seq = np.concatenate([np.flatnonzero(self.ruled), self.order])
        c, k = cands, layout.window
        # per pair in ``seq``: a -> b (leave a at i, land on b at j + k), then b -> a
        ends = np.stack(
            [
                np.stack([c.clip_a[seq], c.frame_a[seq], c.clip_b[seq], c.frame_b[seq] + k], axis=1),
                np.stack([c.clip_b[seq], c.frame_b[seq], c.clip_a[seq], c.frame_a[seq] + k], axis=1),
            ],
            axis=1,
        ).astype(np.int64)  # (pairs, direction, src clip / src frame / dst clip / dst frame)
        allowed = np.stack([c.forward[seq], c.backward[seq]], axis=1)
        ends = ends[allowed]  # transitions in ``seq`` order, each pair's allowed directions
        keys = np.concatenate([ends[:, 0] * (1 << 32) + ends[:, 1], ends[:, 2] * (1 << 32) + ends[:, 3]])
        nodes, inverse = np.unique(keys, return_inverse=True)
        self.node_clip = (nodes >> 32).astype(np.int32)
        self.node_frame = (nodes & 0xFFFFFFFF).astype(np.int32)
        self.src, self.dst = inverse[: ends.shape[0]], inverse[ends.shape[0] :]
        self.edge_pair = np.repeat(seq, allowed.sum(axis=1))
        # transitions in force with the m cheapest free pairs: the first upto[m]
        per_pair = allowed.sum(axis=1)
        self.upto = np.concatenate([[0], np.cumsum(per_pair)])[int(self.ruled.sum()) :]
        self._shares: dict[int, tuple[float, float]] = {}
        self._labels: dict[int, np.ndarray] = {}  # component of each node, per probe (small: nodes <= frames)

    def count_below(self, threshold: float) -> int:
        """How many free pairs a threshold accepts."""
        return int(np.searchsorted(self.sorted_rms, threshold, side="right"))

    def mask(self, m: int) -> np.ndarray:
        """The pairs in force with the ``m`` cheapest free pairs accepted."""
        out = self.ruled.copy()
        out[self.order[:m]] = True
        return out

    def at(self, m: int) -> Components:
        """The components with the ``m`` cheapest free pairs accepted."""
        e = self.upto[m]
        comp = components_of(self.node_clip, self.node_frame, self.src[:e], self.dst[:e])
        self._shares[m] = self.shares(comp)
        self._labels[m] = comp.labels.astype(np.int32)
        return comp

    def labels_at(self, m: int) -> np.ndarray:
        return self._labels[m] if m in self._labels else self.at(m).labels

    def components(self, mask: np.ndarray) -> Components:
        """The components with the pairs in ``mask`` in force."""
        active = mask[self.edge_pair]
        return components_of(self.node_clip, self.node_frame, self.src[active], self.dst[active])

    def shares(self, comp: Components) -> tuple[float, float]:
        """Clip and frame share of the largest component (0, 0 without one)."""
        if comp.largest < 0:
            return 0.0, 0.0
        return comp.clips[comp.largest] / self.layout.members.size, comp.frames[comp.largest] / self.layout.n_frames

    @property
    def probed(self) -> list[int]:
        return sorted(self._shares)

    def shares_at(self, m: int) -> tuple[float, float]:
        return self._shares[m] if m in self._shares else self.shares(self.at(m))

    def smallest(self, lo: int, hi: int, holds) -> int:  # noqa: ANN001 - Components -> bool
        """The smallest m in [lo, hi] whose components satisfy ``holds`` (monotone), else hi."""
        while lo < hi:
            mid = (lo + hi) // 2
            if holds(self.at(mid)):
                hi = mid
            else:
                lo = mid + 1
        return lo


def coverage_curve(conn: Connector, upto: float, extra: tuple[float, ...] = ()) -> np.ndarray:
    """(threshold, clip share, frame share) of the largest component, over the candidates' range:
    evenly in value, evenly in rank, at ``extra`` and at every count already probed."""
    if conn.sorted_rms.size == 0:
        return np.zeros((0, 3))
    top = conn.count_below(min(upto, float(conn.sorted_rms[-1])))
    lo, hi = float(conn.sorted_rms[0]), float(conn.sorted_rms[top - 1])
    by_value = [conn.count_below(t) for t in np.linspace(lo, hi, CURVE_POINTS)]
    by_rank = np.linspace(1, top, CURVE_POINTS).astype(np.int64).tolist()
    counts = sorted({*by_value, *by_rank, *(conn.count_below(t) for t in extra), *(m for m in conn.probed if m > 0)})
    return np.array([(conn.sorted_rms[m - 1], *conn.shares_at(m)) for m in counts if 0 < m <= top], dtype=np.float64)


def _spans(comp: Components, label: int, n_clips: int) -> tuple[np.ndarray, np.ndarray]:
    """Per clip, the first and last node frame of a component (+big / -big where it has none)."""
    sel = comp.labels == label
    lo = np.full(n_clips, np.iinfo(np.int64).max // 4)
    hi = np.full(n_clips, -(np.iinfo(np.int64).max // 4))
    np.minimum.at(lo, comp.node_clip[sel], comp.node_frame[sel])
    np.maximum.at(hi, comp.node_clip[sel], comp.node_frame[sel])
    return lo, hi


class _Roles:
    """Which pairs can carry the way into a group (entry) or out of it (exit).

    A transition leaving clip A at frame i is reachable from a component with a node in A at or
    before i (play on to it); one landing at frame f reaches the component if it has a node in A
    at or after f. A pair (a, i) ~ (b, j) gives a -> b (leave a at i, land on b at j + k) and
    b -> a (leave b at j, land on a at i + k). Either side may be the main component's.
    """

    def __init__(self, c: Candidates, k: int, main: tuple[np.ndarray, np.ndarray]):
        self.c, self.k = c, k
        lo_m, hi_m = main
        # main on side a / side b: may the way in leave main there, may the way out land there
        self.leave_main = (lo_m[c.clip_a] <= c.frame_a, lo_m[c.clip_b] <= c.frame_b)
        self.land_main = (c.frame_a + k <= hi_m[c.clip_a], c.frame_b + k <= hi_m[c.clip_b])

    def group_options(self, lo_g: np.ndarray, hi_g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Entry and exit masks for a group with per-clip spans [lo_g, hi_g]."""
        c, k = self.c, self.k
        entry = (self.leave_main[0] & c.forward & (c.frame_b + k <= hi_g[c.clip_b])) | (
            self.leave_main[1] & c.backward & (c.frame_a + k <= hi_g[c.clip_a])
        )
        exit_ = (self.land_main[0] & c.backward & (lo_g[c.clip_b] <= c.frame_b)) | (
            self.land_main[1] & c.forward & (lo_g[c.clip_a] <= c.frame_a)
        )
        return entry, exit_

    def loose(self, clip: int) -> tuple[int, int] | None:
        """Two pairs on a clip of no strong part: in at frame L, out at D >= L, the worse one cheapest."""
        c, k = self.c, self.k
        on_b, on_a = c.clip_b == clip, c.clip_a == clip
        entry = (self.leave_main[0] & c.forward & on_b) | (self.leave_main[1] & c.backward & on_a)
        exit_ = (self.land_main[0] & c.backward & on_b) | (self.land_main[1] & c.forward & on_a)
        frame = np.where(on_b, c.frame_b, c.frame_a)  # the frame on ``clip`` of each pair
        ins, outs = np.flatnonzero(entry), np.flatnonzero(exit_)
        if ins.size == 0 or outs.size == 0:
            return None
        ins = ins[np.argsort(frame[ins] + k, kind="stable")]
        best_in = np.minimum.accumulate(c.rms[ins])  # cheapest way in landing at or before ...
        where = np.searchsorted(frame[ins] + k, frame[outs], side="right") - 1
        ok = where >= 0
        if not ok.any():
            return None
        outs, where = outs[ok], where[ok]
        worse = np.maximum(c.rms[outs], best_in[where])
        pick = int(np.argmin(worse))
        first_in = ins[: where[pick] + 1]
        return int(first_in[np.argmin(c.rms[first_in])]), int(outs[pick])


def _cheapest(mask: np.ndarray, rms: np.ndarray) -> int | None:
    idx = np.flatnonzero(mask)
    return int(idx[np.argmin(rms[idx])]) if idx.size else None


def find_bridges(conn: Connector, mask: np.ndarray, threshold: float, bound: float) -> np.ndarray:
    """Pairs above the threshold (at most ``bound``, never one a rule bounds) that join the groups
    the threshold leaves out to the main component, by their cheapest way in and out.

    Like Prim's tree, one group joins per round, the one whose worse bridge is cheapest, and the
    main component grows by it before the next is chosen, so a far group can come in through a
    nearer one. A group is the strong part holding an outside clip (the one with the most clips);
    a clip in none joins on its own by a way in and a later way out. With ``bound`` above the
    ceiling (:mod:`.threshold`'s rough bound), a group any bridge under the ceiling can join still
    joins by it, as the cheapest way is chosen; only the groups none can join take rough ones.
    """
    c, lay = conn.cands, conn.layout
    n_clips = lay.lengths.size
    eligible = c.free & (c.rms > threshold) & (c.rms <= bound) & (c.forward | c.backward)
    mask = mask.copy()
    chosen: list[int] = []
    for _ in range(lay.members.size):
        comp = conn.components(mask)
        if comp.largest < 0:
            break
        held = set(comp.held().tolist())
        outside = [int(x) for x in lay.members if int(x) not in held]
        away = np.zeros(n_clips, dtype=bool)
        away[outside] = True
        # only pairs with a side outside the main component can join anything to it
        near = np.flatnonzero(eligible & ~mask & (away[c.clip_a] | away[c.clip_b]))
        sub = c.subset(near)
        roles = _Roles(sub, lay.window, _spans(comp, comp.largest, n_clips))
        options: list[tuple[float, int, list[int]]] = []
        for clip in outside:
            label = _group_of(comp, clip)
            if label >= 0:
                entry, exit_ = roles.group_options(*_spans(comp, label, n_clips))
                e, x = _cheapest(entry, sub.rms), _cheapest(exit_, sub.rms)
                if e is not None and x is not None:
                    options.append((max(sub.rms[e], sub.rms[x]), -int(comp.clips[label]), [e, x]))
            pair = roles.loose(clip)
            if pair is not None:
                options.append((float(sub.rms[list(pair)].max()), -1, list(pair)))
        if not options:
            break
        pick = near[min(options, key=lambda o: (o[0], o[1]))[2]].tolist()
        mask[pick] = True
        chosen += pick
    return np.array(sorted(set(chosen)), dtype=np.int64)


def _group_of(comp: Components, clip: int) -> int:
    """The strong part (of two or more nodes) holding ``clip`` with the most clips, or -1."""
    sel = comp.node_clip == clip
    labels = np.unique(comp.labels[sel])
    sizes = np.bincount(comp.labels, minlength=comp.clips.size)
    labels = labels[sizes[labels] >= 2]
    if labels.size == 0:
        return -1
    return int(labels[np.argmax(comp.clips[labels])])


def bridges_of(c: Candidates, picks: np.ndarray) -> list[Bridge]:
    return [
        Bridge(int(c.clip_a[p]), int(c.frame_a[p]), int(c.clip_b[p]), int(c.frame_b[p]), float(c.rms[p]))
        for p in picks
    ]


def explain_lost(
    conn: Connector, start: int, final: Components, at_threshold: Components, refine: int = REFINE_PROBES
) -> list[LostClip]:
    """Each member clip the final graph lacks: the strong part it fell into at the chosen threshold
    and the smallest threshold that would join it to the main component.

    The probes made so far (the threshold search, the curve) bracket every lost clip at once;
    then up to ``refine`` more probes bisect the brackets, so the answer is exact when the
    lost clips are few and a threshold that keeps the clip (the bracket's top) otherwise.
    """
    held = set(final.held().tolist())
    lost = [int(x) for x in conn.layout.members if int(x) not in held]
    if not lost or at_threshold.largest < 0:
        return [LostClip(x, (), None) for x in lost]
    ref = int(np.flatnonzero(at_threshold.labels == at_threshold.largest)[0])  # a node of the main part
    nodes = {clip: np.flatnonzero(conn.node_clip == clip) for clip in lost}

    def joined(m: int, clip: int) -> bool:
        labels = conn.labels_at(m)
        return bool(np.any(labels[nodes[clip]] == labels[ref]))

    top = conn.sorted_rms.size
    conn.labels_at(top)
    below: dict[int, int] = {}  # the last probe that does not join the clip, and the first that does
    above: dict[int, int] = {}
    for m in [m for m in conn.probed if m >= start]:
        for clip in lost:
            if clip in above:
                continue
            if joined(m, clip):
                above[clip] = m
            else:
                below[clip] = m
    for clip in sorted(above, key=lambda c: above[c] - below.get(c, start)):
        lo = below.get(clip, start) + 1
        while lo < above[clip] and refine > 0:
            mid = (lo + above[clip]) // 2
            refine -= 1
            if joined(mid, clip):
                above[clip] = mid
            else:
                lo = mid + 1
    out = []
    for clip in lost:
        label = _group_of(at_threshold, clip)
        part = tuple(int(x) for x in at_threshold.clips_of(label)) if label >= 0 else ()
        keep_at = float(conn.sorted_rms[above[clip] - 1]) if clip in above and above[clip] > 0 else None
        out.append(LostClip(clip, part, keep_at))
    return out
