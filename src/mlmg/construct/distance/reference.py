"""The direct, per-pair form of Kovar's windowed point-cloud distance, and a dense two-clip block.

These are what the fast scan is checked against, and what plots of small clips use: they hold
whole windows or whole matrices, so they are not for large inputs.
"""

from __future__ import annotations

import math

import numpy as np

from mlmg.construct.distance.features import check_inputs, pair_alignment, rms_from_d, window_features
from mlmg.motion.alignment import apply_alignment


def reference_window_distance(
    pa: np.ndarray,
    pb: np.ndarray,
    i: int,
    j: int,
    w: np.ndarray,
    k: int,
    align: bool = True,
) -> tuple[float, float, float, float]:
    """Distance between window i of ``pa`` and window j of ``pb`` straight from the k*J points.

    Kovar, Gleicher & Pighin (2002), with B the cloud that moves: with weighted sums
    xbar = sum w x (A), xbar' = sum w x' (B) and W = sum of all weights,

        theta = atan2(sum w (x z' - x' z) - (xbar zbar' - xbar' zbar) / W,
                      sum w (x x' + z z') - (xbar xbar' + zbar zbar') / W)
        x0 = (xbar - xbar' cos(theta) - zbar' sin(theta)) / W
        z0 = (zbar + xbar' sin(theta) - zbar' cos(theta)) / W

    and D is then summed by actually moving B's points (module docstring convention), so the
    closed form is checked by what it claims. Returns ``(rms, theta, x0, z0)``, rms =
    sqrt(D / W). With ``align=False`` nothing moves: theta = x0 = z0 = 0.
    """
    a = np.asarray(pa, dtype=np.float64)[i : i + k].reshape(-1, 3)
    b = np.asarray(pb, dtype=np.float64)[j : j + k].reshape(-1, 3)
    wt = np.tile(np.asarray(w, dtype=np.float64), k)
    total = wt.sum()
    theta = x0 = z0 = 0.0
    if align:
        xa, za, xb, zb = a[:, 0], a[:, 2], b[:, 0], b[:, 2]
        sxa, sza, sxb, szb = wt @ xa, wt @ za, wt @ xb, wt @ zb
        num = wt @ (xa * zb - xb * za) - (sxa * szb - sxb * sza) / total
        den = wt @ (xa * xb + za * zb) - (sxa * sxb + sza * szb) / total
        theta = math.atan2(num, den)
        c, s = math.cos(theta), math.sin(theta)
        x0 = (sxa - sxb * c - szb * s) / total
        z0 = (sza + sxb * s - szb * c) / total
        b = apply_alignment(b, theta, x0, z0)
    d = float(wt @ np.sum((a - b) ** 2, axis=1))
    return math.sqrt(d / total), float(theta), float(x0), float(z0)


def distance_block(
    pa: np.ndarray,
    pb: np.ndarray,
    w: np.ndarray,
    k: int,
    align: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Full (windows of A) x (windows of B) matrices ``(rms, theta, x0, z0)`` for two clips.

    For plots and tests on small clips: it holds whole matrices. Same features and formula as
    :func:`scan` (the same exact GEMM), but windows are summed plainly in float64 with numpy.
    """
    clips, w = check_inputs([pa, pb], w, k)
    feat = window_features(clips, w, k, align)
    ra = np.arange(feat.frame0[0], feat.frame0[0] + feat.n_frames[0])
    rb = np.arange(feat.frame0[1], feat.frame0[1] + feat.n_frames[1])
    na, nb = ra.size - k + 1, rb.size - k + 1
    g = feat.fa[ra] @ feat.fbt[:, rb]
    wj = feat.w_joint
    if align:
        g2 = feat.fa[ra] @ feat.fbt2[:, rb]
        g3 = feat.fa3[ra] @ feat.fbt3[:, rb]
        g += wj * (np.outer(feat.cx[ra], feat.cx[rb]) + np.outer(feat.cz[ra], feat.cz[rb]))
        g2 += wj * (np.outer(feat.cx[ra], feat.cz[rb]) - np.outer(feat.cz[ra], feat.cx[rb]))
        h = [sum(m[t : t + na, t : t + nb] for t in range(k)) for m in (g, g2, g3)]
        r, c = np.meshgrid(ra[:na], rb[:nb], indexing="ij")
        tw = k * wj
        a = h[0] - tw * (feat.cbx[r] * feat.cbx[c] + feat.cbz[r] * feat.cbz[c])
        b = h[1] - tw * (feat.cbx[r] * feat.cbz[c] - feat.cbz[r] * feat.cbx[c])
        d = feat.e[r] + feat.e[c] - 2.0 * h[2] - 2.0 * np.hypot(a, b)
        theta, x0, z0 = pair_alignment(feat, feat, r, c, a, b)
    else:
        h = sum(g[t : t + na, t : t + nb] for t in range(k))
        d = feat.e[ra[:na], None] + feat.e[None, rb[:nb]] - 2.0 * h
        theta = x0 = z0 = np.zeros((na, nb))
    return rms_from_d(d, k * wj), theta, x0, z0
