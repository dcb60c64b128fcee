"""The fused numba tile kernel: window sums along diagonals, D, strict 8-neighbour minima and OMS
segment minima in one pass over strips of GEMM output.

Each frame-pair sum G is turned once into float64 (its exact centroid part added) and kept in a
ring of the last k + 1 frame rows; window sums H(r, c) = sum_t G(r+t, c+t) follow the diagonal
recurrence, restarted by a direct sum at rows and columns fixed by clip frames, so H depends on
its own window pair only, never on where a tile or strip starts, and drifts over a few dozen
steps at most. Loops run over range(size) of views, so numba knows indices are non-negative
and vectorizes them.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mlmg.errors import BuildError

# Histogram of minima, log-spaced in RMS: bin 0 is [0, HIST_LO), then HIST_PER_DECADE bins a
# decade up to HIST_LO * 10**HIST_DECADES; the last bin also takes anything larger.
HIST_LO = 1e-6
HIST_PER_DECADE = 500
HIST_DECADES = 14
HIST_BINS = 1 + HIST_PER_DECADE * HIST_DECADES


@njit(nogil=True, cache=True)
def _take_cross(ring, g, xr, zr, cx, cz, wj):
    """ring = G1 + wj (xr cx + zr cz): a GEMM row of G1 with its exact centroid part (the GEMM
    saw coordinates relative to frame centroids). One short loop per component vectorizes."""
    for u in range(ring.size):
        ring[u] = np.float64(g[u]) + wj * (xr * cx[u] + zr * cz[u])


@njit(nogil=True, cache=True)
def _take_aligned(r1, r2, r3, g1, g2, g3, xr, zr, cxc, czc, wj):
    """One frame row of the strip's G into the rings (1-D views of equal length): G2's centroid
    part is wj (xr cz - zr cx), G3 (heights) has none."""
    _take_cross(r1, g1, xr, zr, cxc, czc, wj)
    _take_cross(r2, g2, -zr, xr, cxc, czc, wj)
    _take_plain(r3, g3)


@njit(nogil=True, cache=True)
def _take_plain(r1, g1):
    for u in range(r1.size):
        r1[u] = np.float64(g1[u])


@njit(nogil=True, cache=True)
def _add_row(h, src):
    for c in range(h.size):
        h[c] += src[c]


@njit(nogil=True, cache=True)
def _window_row(ring, r, k, lo, hi, h):
    """h = sum_{t<k} ring[(r+t) % slots][c+t] for c in [lo, hi) (h a view of that range), in the
    order t = 0..k-1: a restart of the recurrence. The first row is copied by a loop: a slice
    assignment compiles numba's shape-mismatch message (string formatting, seconds of compile)."""
    n = ring.shape[0]
    first = ring[r % n]
    for c in range(hi - lo):
        h[c] = first[lo + c]
    for t in range(1, k):
        _add_row(h, ring[(r + t) % n, lo + t : hi + t])


@njit(nogil=True, cache=True)
def _restart_columns(rings, slots, cols, h):
    """h[q, c] = sum_t rings[q, slots[t], c + t] at the columns ``cols`` (a restart)."""
    for u in range(cols.size):
        c = cols[u]
        for q in range(rings.shape[0]):
            s = rings[q, slots[0], c]
            for t in range(1, slots.size):
                s += rings[q, slots[t], c + t]
            h[q, c] = s


@njit(nogil=True, cache=True)
def _recur(h, h_prev, head, tail):
    """H(r, c) = H(r-1, c-1) + G(r-1+k, c-1+k) - G(r-1, c-1) (1-D views, aligned by c)."""
    for c in range(h.size):
        h[c] = h_prev[c] + head[c] - tail[c]


@njit(nogil=True, cache=True, inline="always")
def _centred(h1, h2, xr, zr, cbx, cbz, tw):
    """The centred cross sums (a, b) of one window pair, theta = atan2(b, a): the one place
    their formula lives, so D's and a recorded candidate's are the same bits."""
    return h1 - tw * (xr * cbx + zr * cbz), h2 - tw * (xr * cbz - zr * cbx)


@njit(nogil=True, cache=True)
def _d_aligned(drow, h1, h2, h3, er, xr, zr, e, cbx, cbz, tw):
    """D of one row (1-D views). a and b are not kept: the few minima recorded take theirs
    from the row's H again (:func:`_record_centred`)."""
    for c in range(drow.size):
        a, b = _centred(h1[c], h2[c], xr, zr, cbx[c], cbz[c], tw)
        drow[c] = er + e[c] - 2.0 * h3[c] - 2.0 * np.sqrt(a * a + b * b)


@njit(nogil=True, cache=True)
def _record_centred(out_i, out_c, n0, n1, h1, h2, xr, zr, cbx, cbz, tw):
    """a, b of the candidates recorded in [n0, n1) of one row, from that row's H."""
    for u in range(n0, n1):
        c = out_i[u, 1]
        out_c[u, 1], out_c[u, 2] = _centred(h1[c], h2[c], xr, zr, cbx[c], cbz[c], tw)


@njit(nogil=True, cache=True)
def _d_plain(drow, h1, er, e):
    for c in range(drow.size):
        drow[c] = er + e[c] - 2.0 * h1[c]


@njit(nogil=True, cache=True, fastmath={"nnan", "nsz"})
def _fold_min(acc, drow):
    """acc = min(acc, drow) (1-D views): one row of a row segment into its column minima."""
    for c in range(acc.size):
        acc[c] = min(acc[c], drow[c])


@njit(nogil=True, cache=True, fastmath={"nnan", "nsz"})
def _flush_segment(acc, runs, srow):
    """A finished row segment: srow[seg] = min(srow[seg], min of acc over each run (lo, hi,
    seg) of columns); ``acc`` (indexed by column + 1) is then reset to inf."""
    for u in range(runs.shape[0]):
        m = srow[runs[u, 2]]
        for c in range(runs[u, 0] + 1, runs[u, 1] + 1):
            m = min(m, acc[c])
        srow[runs[u, 2]] = m
    acc[:] = np.inf


@njit(nogil=True, cache=True)
def _minimum_flags(up, mid, dn, flags):
    """flags[p] = 1 where mid[p] is below its 8 neighbours (vectorizes; positions 1..n)."""
    for p in range(1, mid.size - 1):
        m = min(min(min(mid[p - 1], mid[p + 1]), min(up[p - 1], up[p])),
                min(min(up[p + 1], dn[p - 1]), min(dn[p], dn[p + 1])))
        flags[p] = mid[p] < m


@njit(nogil=True, cache=True)
def _detect(dr, ar, br, flags, rm, c_lo, c_hi, p_off, ids_r, ids_c, gap, thr, tw, hist, out_i, out_c, n_out):
    """Strict 8-neighbour minima of row rm (ring slot rm % 3 of D) in columns [c_lo, c_hi):
    counted in the histogram, recorded if D <= thr[piece r, piece c]. Returns the new record
    count. ``ids_*`` = (clip, frame within the clip, piece) per window: pairs of one clip closer
    than ``gap`` frames are no candidates.

    Minima are rare (about one pair in a thousand), so the flags are scanned 8 at a time."""
    mid, arow, brow = dr[rm % 3], ar[rm % 3], br[rm % 3]
    _minimum_flags(dr[(rm + 2) % 3], mid, dr[(rm + 1) % 3], flags)
    words = flags.view(np.uint64)
    cr, fr, pr = ids_r[0, rm], ids_r[1, rm], ids_r[2, rm]
    clip_c, frame_c, piece_c = ids_c[0], ids_c[1], ids_c[2]
    for u in range((c_lo + p_off) // 8, (c_hi + p_off + 7) // 8):
        if words[u] == 0:
            continue
        for p in range(max(8 * u, c_lo + p_off), min(8 * u + 8, c_hi + p_off)):
            c = p - p_off
            if flags[p] == 0 or (cr == clip_c[c] and abs(frame_c[c] - fr) < gap):
                continue
            v = mid[p]
            rms = math.sqrt(max(v, 0.0) / tw)
            b = 0
            if rms >= HIST_LO:
                b = min(HIST_BINS - 1, 1 + int(HIST_PER_DECADE * math.log10(rms / HIST_LO)))
            hist[b] += 1
            if v <= thr[pr, piece_c[c]]:
                out_i[n_out, 0] = rm
                out_i[n_out, 1] = c
                out_c[n_out, 0] = v
                out_c[n_out, 1] = arow[p]
                out_c[n_out, 2] = brow[p]
                n_out += 1
    return n_out


@njit(nogil=True, cache=True)
def strip_kernel(align, g1, g2, g3, g_f0, g_f1, g_c0, sr0, sr1, geo, k, fpar, cxr, czr, er, cbxr, cbzr,
                 ids_r, seg_r, restart_r, cxc, czc, ec, cbxc, cbzc, ids_c, restart_c, thr, gap,
                 rings, h, dr, ab, flags, hist, out_i, out_c, runs, mloc, seg_acc, seg_state):
    """Window rows [sr0, sr1) of one tile; returns how many minima it recorded in out_i / out_c.

    ``g1``/``g2``/``g3`` hold G for frame rows [g_f0, g_f1) and frame columns from g_c0 (only g1
    without alignment); each row goes into ``rings`` (components x (k + 1) slots x frame
    columns, slot = frame % (k + 1)) when first needed. ``geo`` = (nr, ri0, ri1, nc, ci0, ci1,
    diag, oms): window rows and columns of the tile, the interior ones (the rest is a one-window
    halo), whether the tile is on the diagonal (rows and columns are the same layout; only
    columns >= row - 1 are needed) and whether to fold OMS minima into ``mloc``. ``fpar`` = (sum
    w, k sum w). ``ids_*`` = (clip, frame, piece) per window and ``thr[piece r, piece c]`` the D
    bound of a candidate (see :func:`_detect`).

    Window sums follow the recurrence H(r, c) = H(r-1, c-1) + G(r-1+k, c-1+k) - G(r-1, c-1) in
    float64, restarted by a direct sum of the k terms on every row ``restart_r`` marks and at
    every column of the sorted list ``restart_c``. The marks are clip frames (see
    :mod:`mlmg.construct.distance.tile`), so each H is the same sum from the same start in any
    tiling. State carried from strip to strip: the rings, the last two rows of H (``h``, by row
    parity), the last three rows of D (``dr``, indexed by column + 1; ``ab`` is zeros of its
    shape, the detector's a and b, which the recorded minima take from H instead) and the open
    row segment's column minima (``seg_acc``, its table row in ``seg_state[0]``).
    """
    nr, ri0, ri1, nc, ci0, ci1, diag, oms = geo[0], geo[1], geo[2], geo[3], geo[4], geo[5], geo[6], geo[7]
    wj, tw = fpar[0], fpar[1]
    wcf = nc + k - 1  # frame columns
    n_slots = rings.shape[1]
    n_comp = rings.shape[0]
    slots = np.empty(k, dtype=np.int64)
    count = np.int64(0)  # not the literal 0: _detect would compile a second time for it
    for r in range(sr0, sr1):
        # the rings hold frame rows r - 1 .. r + k - 1: take in the one this row adds (all of
        # the strip's earlier ones on its first row)
        for f in range(g_f0 if r == sr0 else r + k - 1, r + k):
            lo = max(g_c0, f - k - 1) if diag else 0
            if lo >= wcf:
                continue
            gr, slot, u0, u1 = f - g_f0, f % n_slots, lo - g_c0, wcf - g_c0
            if align:
                _take_aligned(rings[0, slot, lo:wcf], rings[1, slot, lo:wcf], rings[2, slot, lo:wcf],
                              g1[gr, u0:u1], g2[gr, u0:u1], g3[gr, u0:u1], cxr[f], czr[f], cxc[lo:wcf],
                              czc[lo:wcf], wj)
            else:
                _take_plain(rings[0, slot, lo:wcf], g1[gr, u0:u1])
        lo = max(0, r - 1) if diag else 0
        slot = r % 3
        if lo >= nc:
            dr[slot, :] = np.inf
        elif er[r] == np.inf:
            dr[slot, lo + 1 : nc + 1] = np.inf
        else:
            hc, hp = h[r % 2], h[(r + 1) % 2]
            if restart_r[r]:
                for q in range(n_comp):
                    _window_row(rings[q], r, k, lo, nc, hc[q, lo:nc])
            else:
                l1 = max(lo, 1)
                head, tail = (r + k - 1) % n_slots, (r - 1) % n_slots
                for q in range(n_comp):
                    _recur(hc[q, l1:nc], hp[q, l1 - 1 : nc - 1], rings[q, head, l1 + k - 1 : nc + k - 1],
                           rings[q, tail, l1 - 1 : nc - 1])
                for t in range(k):
                    slots[t] = (r + t) % n_slots
                _restart_columns(rings, slots, restart_c[np.searchsorted(restart_c, lo) :], hc)
            drow = dr[slot, lo + 1 : nc + 1]
            if align:
                _d_aligned(drow, hc[0, lo:nc], hc[1, lo:nc], hc[2, lo:nc], er[r], cbxr[r], cbzr[r], ec[lo:nc],
                           cbxc[lo:nc], cbzc[lo:nc], tw)
            else:
                _d_plain(drow, hc[0, lo:nc], er[r], ec[lo:nc])
        # OMS: the rows of one segment fold into column minima, reduced over the column segments
        # when the row segment ends (on the diagonal, columns >= r only: the values below are the
        # same pairs the other way round, with other rounding)
        if oms:
            here = seg_r[r] if ri0 <= r < ri1 and lo < nc and er[r] != np.inf else -1
            if here != seg_state[0]:
                if seg_state[0] >= 0:
                    _flush_segment(seg_acc, runs, mloc[seg_state[0]])
                seg_state[0] = here
            if here >= 0:
                first = r if diag else 0
                _fold_min(seg_acc[first + 1 : nc + 1], dr[slot, first + 1 : nc + 1])
            if r == nr - 1 and seg_state[0] >= 0:
                _flush_segment(seg_acc, runs, mloc[seg_state[0]])
                seg_state[0] = -1
        # minima of row r - 1 now that its lower neighbours are known; the last interior
        # row, when no halo row follows it (bottom of the tile), against a row of inf
        if ri0 <= r - 1 < ri1:  # (np.int64(1): a literal 1 would compile _detect apart from _matrix_minima's)
            n0 = count
            count = _detect(dr, ab, ab, flags, r - 1, max(ci0, r) if diag else ci0, ci1, np.int64(1),
                            ids_r, ids_c, gap, thr, tw, hist, out_i, out_c, count)
            if align and count > n0:
                hm = h[(r - 1) % 2]
                _record_centred(out_i, out_c, n0, count, hm[0], hm[1], cbxr[r - 1], cbzr[r - 1], cbxc, cbzc, tw)
        if r == ri1 - 1 and nr == ri1:
            dr[(r + 1) % 3, :] = np.inf
            n0 = count
            count = _detect(dr, ab, ab, flags, r, max(ci0, r + 1) if diag else ci0, ci1, np.int64(1),
                            ids_r, ids_c, gap, thr, tw, hist, out_i, out_c, count)
            if align and count > n0:
                hm = h[r % 2]
                _record_centred(out_i, out_c, n0, count, hm[0], hm[1], cbxr[r], cbzr[r], cbxc, cbzc, tw)
    return count


@njit(nogil=True, cache=True)
def oms_piece_sums(mloc, piece_r, seg_r, piece_c, seg_c, same_clip, diag, tw, scale, out):  # noqa: ANN001, ANN201
    """out[piece r, piece c] += the tile's segment-pair minima as integer rms units (rint(rms x
    scale)), in one pass: a clip against itself counts pair (u, v), u < v, twice (it stands for
    (v, u) too: D is symmetric) and (u, u) once; a diagonal tile skips the lower triangle."""
    for i in range(mloc.shape[0]):
        pr, sr = piece_r[i], seg_r[i]
        for j in range(mloc.shape[1]):
            pc, sc = piece_c[j], seg_c[j]
            same = same_clip[pr, pc]
            if diag and (pr > pc or (same and sr > sc)):
                continue
            weight = 2 if same and sr != sc else 1
            out[pr, pc] += np.int64(np.rint(math.sqrt(max(mloc[i, j], 0.0) / tw) * scale)) * weight


def _matrix_minima(d, out_i, out_c):
    """Feed a whole matrix through :func:`_detect`, row by row, as :func:`strip_kernel` does."""
    rows, cols = d.shape
    dr = np.full((3, cols + 2), np.inf)
    ab = np.zeros((3, cols + 2))
    flags = np.zeros(-(-(cols + 2) // 8) * 8, dtype=np.uint8)
    hist = np.zeros(HIST_BINS, dtype=np.int64)
    own = np.arange(max(rows, cols))  # every window its own clip, gap 0: no gap rule
    ids = np.stack([own, own, np.zeros_like(own)])
    thr = np.full((1, 1), np.inf)
    if rows:
        dr[0, 1 : cols + 1] = d[0]
    count = 0
    for r in range(rows):
        dr[(r + 1) % 3, :] = np.inf
        if r + 1 < rows:
            dr[(r + 1) % 3, 1 : cols + 1] = d[r + 1]
        count = _detect(dr, ab, ab, flags, r, 0, cols, 1, ids, ids, 0, thr, 1.0, hist, out_i, out_c, count)
    return count


def find_local_minima(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of the strict local minima of a matrix in the 8-neighbourhood.

    A cell is a minimum if it is below each neighbour that exists (a plateau of equal values
    has none; inf is never a minimum). It runs the detector of :func:`scan`'s kernel, so the
    rule can be checked on a hand-made surface.
    """
    d = np.ascontiguousarray(d, dtype=np.float64)
    if d.ndim != 2:
        raise BuildError(f"find_local_minima needs a matrix, got shape {d.shape}")
    cap = (d.shape[0] // 2 + 1) * (d.shape[1] // 2 + 1)
    out_i = np.empty((cap, 2), dtype=np.int64)
    n = _matrix_minima(d, out_i, np.empty((cap, 3)))
    return out_i[:n, 0].copy(), out_i[:n, 1].copy()
