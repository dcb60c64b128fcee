"""The fused numba tile kernel: fixed-point diagonal window sums, D, strict 8-neighbour minima and
OMS segment minima in one pass over a strip of GEMM output.

Each frame-pair sum G becomes a fixed-point int64 number and the window sums along diagonals
follow H(i+1, j+1) = H(i, j) + G(i+k, j+k) - G(i, j). Integer sums are exact, so the recurrence
never drifts.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mlmg.errors import BuildError

# Histogram of minima, log-spaced in RMS: bin 0 is [0, HIST_LO), then HIST_PER_DECADE bins a
# Histogram of minima, log-spaced in RMS: bin 0 is [0, HIST_LO), then HIST_PER_DECADE bins a
# decade up to HIST_LO * 10**HIST_DECADES; the last bin also takes anything larger.
HIST_LO = 1e-6
HIST_PER_DECADE = 500
HIST_DECADES = 14
HIST_BINS = 1 + HIST_PER_DECADE * HIST_DECADES


@njit(cache=True)
def _q(g, term, scale):
    """A frame-pair sum in fixed point: GEMM part plus its exact float64 centroid part."""
    return np.int64((np.float64(g) + term) * scale)


@njit(cache=True)
def _exact(g12, g3, align, wc, gr, gc, fr, fc, k, cx, cz, wj, s12, s3):
    """Window sums H1, H2, H3 at one pair from its k frame pairs (start of a recurrence).

    Must round exactly like :func:`_advance_aligned` so both give the same integers."""
    h1 = np.int64(0)
    h2 = np.int64(0)
    h3 = np.int64(0)
    for t in range(k):
        if align:
            xr, zr, xc, zc = cx[fr + t], cz[fr + t], cx[fc + t], cz[fc + t]
            h1 += _q(g12[gr + t, gc + t], wj * (xr * xc + zr * zc), s12)
            h2 += _q(g12[gr + t, wc + gc + t], wj * (xr * zc - zr * xc), s12)
            h3 += _q(g3[gr + t, gc + t], 0.0, s3)
        else:
            h1 += _q(g12[gr + t, gc + t], 0.0, s12)
    return h1, h2, h3


@njit(nogil=True, cache=True)
def _advance_aligned(h1, h2, h3, g1h, g2h, g3h, g1t, g2t, g3t, xr_h, zr_h, xr_t, zr_t,
                     xh, zh, xt, zt, wj, s12, s3):
    """H(r, c) = H(r-1, c-1) + G(r-1+k, c-1+k) - G(r-1, c-1) along one row (1-D views:
    h* at the row's diagonals, g*h / g*t the head / tail G rows, xh.. the column centroids)."""
    for c in range(h1.size):
        h1[c] += _q(g1h[c], wj * (xr_h * xh[c] + zr_h * zh[c]), s12) - _q(
            g1t[c], wj * (xr_t * xt[c] + zr_t * zt[c]), s12
        )
        h2[c] += _q(g2h[c], wj * (xr_h * zh[c] - zr_h * xh[c]), s12) - _q(
            g2t[c], wj * (xr_t * zt[c] - zr_t * xt[c]), s12
        )
        h3[c] += _q(g3h[c], 0.0, s3) - _q(g3t[c], 0.0, s3)


@njit(nogil=True, cache=True)
def _advance_plain(h1, g1h, g1t, s12):
    for c in range(h1.size):
        h1[c] += _q(g1h[c], 0.0, s12) - _q(g1t[c], 0.0, s12)


@njit(nogil=True, cache=True)
def _d_aligned(drow, arow, brow, h1, h2, h3, er, xr, zr, e, cbx, cbz, tw, i12, i3):
    """D, a, b of one row (1-D views); a and b are the centred cross sums, theta = atan2(b, a)."""
    for c in range(drow.size):
        a = np.float64(h1[c]) * i12 - tw * (xr * cbx[c] + zr * cbz[c])
        b = np.float64(h2[c]) * i12 - tw * (xr * cbz[c] - zr * cbx[c])
        drow[c] = er + e[c] - 2.0 * (np.float64(h3[c]) * i3) - 2.0 * np.sqrt(a * a + b * b)
        arow[c] = a
        brow[c] = b


@njit(nogil=True, cache=True)
def _d_plain(drow, h1, er, e, i12):
    for c in range(drow.size):
        drow[c] = er + e[c] - 2.0 * (np.float64(h1[c]) * i12)


@njit(nogil=True, cache=True, fastmath={"nnan", "nsz"})
def _run_min(d):
    m = np.inf
    for v in d:
        m = min(m, v)
    return m


@njit(nogil=True, cache=True)
def _minimum_flags(up, mid, dn, flags):
    """flags[p] = 1 where mid[p] is below its 8 neighbours (vectorizes; positions 1..n)."""
    for p in range(1, mid.size - 1):
        m = min(min(min(mid[p - 1], mid[p + 1]), min(up[p - 1], up[p])),
                min(min(up[p + 1], dn[p - 1]), min(dn[p], dn[p + 1])))
        flags[p] = mid[p] < m


@njit(nogil=True, cache=True)
def _detect(dr, ar, br, flags, rm, c_lo, c_hi, p_off, clip_of, gap, thr, tw, hist, out_i, out_c,
            n_out):
    """Strict 8-neighbour minima of row rm (ring slot rm % 3 of D) in columns [c_lo, c_hi):
    counted in the histogram, recorded if D <= thr. Returns the new record count.

    Minima are rare (about one pair in a thousand), so the flags are scanned 8 at a time."""
    mid, arow, brow = dr[rm % 3], ar[rm % 3], br[rm % 3]
    _minimum_flags(dr[(rm + 2) % 3], mid, dr[(rm + 1) % 3], flags)
    words = flags.view(np.uint64)
    for u in range((c_lo + p_off) // 8, (c_hi + p_off + 7) // 8):
        if words[u] == 0:
            continue
        for p in range(max(8 * u, c_lo + p_off), min(8 * u + 8, c_hi + p_off)):
            c = p - p_off
            if flags[p] == 0 or (clip_of[rm] == clip_of[c] and c - rm < gap):
                continue
            v = mid[p]
            rms = math.sqrt(max(v, 0.0) / tw)
            b = 0
            if rms >= HIST_LO:
                b = min(HIST_BINS - 1, 1 + int(HIST_PER_DECADE * math.log10(rms / HIST_LO)))
            hist[b] += 1
            if v <= thr:
                out_i[n_out, 0] = rm
                out_i[n_out, 1] = c
                out_c[n_out, 0] = v
                out_c[n_out, 1] = arow[p]
                out_c[n_out, 2] = brow[p]
                n_out += 1
    return n_out


@njit(nogil=True, cache=True)
def strip_kernel(align, g12, g3, g_r0, g_c0, sr0, sr1, geo, k, fpar, cx, cz, e, cbx, cbz, clip_of,
           seg, gap, h, dr, ar, br, flags, hist, out_i, out_c, runs, mloc):
    """Rows [sr0, sr1) of one tile; returns how many minima it recorded in out_i / out_c.

    ``g12`` / ``g3`` hold G for frame rows from g_r0 and frame columns from g_c0 (G1 then G2
    side by side in g12 when aligning). ``geo`` = (rc0, rc1, ri0, ri1, cc0, cc1, ci0, ci1,
    diag, oms, seg_r0): computed and interior rows and columns (interior plus a one-window
    halo), whether the tile is on the diagonal (there only columns >= row - 1 are needed),
    whether to fold OMS minima into ``mloc``. ``fpar`` = (sum w, W, s12, 1/s12, s3, 1/s3, D
    threshold). The state carried from strip to strip: ``h`` (window sums by diagonal) and the
    last three rows of D, a, b (``dr``, ``ar``, ``br``, indexed by column + 1 - ci0).
    """
    rc0, rc1, ri0, ri1, cc0, cc1, ci0, ci1, diag, oms, seg_r0 = (
        geo[0], geo[1], geo[2], geo[3], geo[4], geo[5], geo[6], geo[7], geo[8], geo[9], geo[10]
    )
    wj, tw, s12, i12, s3, i3, thr = fpar[0], fpar[1], fpar[2], fpar[3], fpar[4], fpar[5], fpar[6]
    wc = g12.shape[1] // 2 if align else g12.shape[1]
    p_off = 1 - ci0
    count = 0
    h1, h2, h3 = h[0], h[min(1, h.shape[0] - 1)], h[h.shape[0] - 1]
    for r in range(sr0, sr1):
        lo = max(cc0, r - 1) if diag else cc0
        if lo >= cc1:
            break
        i_off = rc1 - 1 - cc0 - r  # H(r, c) is h[:, c + i_off]: one slot per diagonal
        gr = r - g_r0
        # window sums H(r, c), c in [lo, cc1): exactly on the first row and column, else by
        # the recurrence from row r - 1
        first = lo
        if r == rc0 or lo == cc0:
            last = cc1 if r == rc0 else lo + 1
            for c in range(lo, last):
                v1, v2, v3 = _exact(g12, g3, align, wc, gr, c - g_c0, r, c, k, cx, cz, wj, s12, s3)
                h1[c + i_off] = v1
                if align:
                    h2[c + i_off] = v2
                    h3[c + i_off] = v3
            first = last
        if first < cc1:
            hs, he = first + i_off, cc1 + i_off
            gh, gt = gr - 1 + k, gr - 1
            ch, ct = first - 1 + k - g_c0, first - 1 - g_c0
            n = cc1 - first
            if align:
                fh, ft = r - 1 + k, r - 1
                _advance_aligned(
                    h1[hs:he], h2[hs:he], h3[hs:he],
                    g12[gh, ch : ch + n], g12[gh, wc + ch : wc + ch + n], g3[gh, ch : ch + n],
                    g12[gt, ct : ct + n], g12[gt, wc + ct : wc + ct + n], g3[gt, ct : ct + n],
                    cx[fh], cz[fh], cx[ft], cz[ft],
                    cx[first - 1 + k : cc1 - 1 + k], cz[first - 1 + k : cc1 - 1 + k],
                    cx[first - 1 : cc1 - 1], cz[first - 1 : cc1 - 1], wj, s12, s3,
                )
            else:
                _advance_plain(h1[hs:he], g12[gh, ch : ch + n], g12[gt, ct : ct + n], s12)
        # D of row r (inf where the row's window is not inside one clip)
        slot = r % 3
        drow = dr[slot, lo + p_off : cc1 + p_off]
        hs, he = lo + i_off, cc1 + i_off
        if e[r] == np.inf:
            drow[:] = np.inf
        elif align:
            _d_aligned(drow, ar[slot, lo + p_off : cc1 + p_off], br[slot, lo + p_off : cc1 + p_off],
                       h1[hs:he], h2[hs:he], h3[hs:he], e[r], cbx[r], cbz[r],
                       e[lo:cc1], cbx[lo:cc1], cbz[lo:cc1], tw, i12, i3)
        else:
            _d_plain(drow, h1[hs:he], e[r], e[lo:cc1], i12)
        # OMS: segment minima of row r
        if oms and ri0 <= r < ri1 and seg[r] >= 0:
            srow = mloc[seg[r] - seg_r0]
            for u in range(runs.shape[0]):
                c_a, c_b = max(runs[u, 0], lo), runs[u, 1]
                if c_a < c_b:
                    srow[runs[u, 2]] = min(srow[runs[u, 2]], _run_min(dr[slot, c_a + p_off : c_b + p_off]))
        # minima of row r - 1 now that its lower neighbours are known; the last interior
        # row, when no halo row follows it (bottom of the matrix), against a row of inf
        if ri0 <= r - 1 < ri1:
            count = _detect(dr, ar, br, flags, r - 1, max(ci0, r), ci1, p_off,
                            clip_of, gap, thr, tw, hist, out_i, out_c, count)
        if r == ri1 - 1 and rc1 == ri1:
            dr[(r + 1) % 3, :] = np.inf
            count = _detect(dr, ar, br, flags, r, max(ci0, r + 1), ci1, p_off,
                            clip_of, gap, thr, tw, hist, out_i, out_c, count)
    return count


def _matrix_minima(d, out_i, out_c):
    """Feed a whole matrix through :func:`_detect`, row by row, as :func:`strip_kernel` does."""
    rows, cols = d.shape
    dr = np.full((3, cols + 2), np.inf)
    ab = np.zeros((3, cols + 2))
    flags = np.zeros(-(-(cols + 2) // 8) * 8, dtype=np.uint8)
    hist = np.zeros(HIST_BINS, dtype=np.int64)
    own_clip = np.arange(max(rows, cols))  # every window its own clip, gap 0: no gap rule
    if rows:
        dr[0, 1 : cols + 1] = d[0]
    count = 0
    for r in range(rows):
        dr[(r + 1) % 3, :] = np.inf
        if r + 1 < rows:
            dr[(r + 1) % 3, 1 : cols + 1] = d[r + 1]
        count = _detect(dr, ab, ab, flags, r, 0, cols, 1, own_clip, 0, np.inf, 1.0, hist, out_i,
                        out_c, count)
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
