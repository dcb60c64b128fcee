"""The windowed point-cloud distance: reference, fast scan, local minima, OMS and input errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import SAMPLES, shared_files
from scipy.optimize import minimize_scalar

import mlmg
from mlmg.construct.distance import (
    apply_alignment,
    distance_block,
    find_local_minima,
    inverse_alignment,
    reference_window_distance,
    scan,
)
from mlmg.construct.distance.features import exact_grid, reference_point, window_features
from mlmg.errors import BuildError

K = 10
NAMES = ["walk_normal", "run_happy", "bye_normal", "bow_tired", "guide_happy"]


@pytest.fixture(scope="module")
def clips() -> list[np.ndarray]:
    """World joint positions of a few real clips (trimmed so full matrices stay small)."""
    return [mlmg.load_bvh(SAMPLES / f"dataset-1_{n}_001.bvh").positions()[:160] for n in NAMES]


@pytest.fixture(scope="module")
def local_clips(clips) -> list[np.ndarray]:
    """The same joints relative to the hips, as a child layer compares them (align=False)."""
    return [p - p[:, 1:2] for p in clips]


@pytest.fixture(scope="module")
def weights(clips) -> np.ndarray:
    return np.linspace(0.5, 1.5, clips[0].shape[1])


def keys(res) -> list[tuple[int, int, int, int]]:
    cols = (res.pairs.clip_a, res.pairs.frame_a, res.pairs.clip_b, res.pairs.frame_b)
    return list(zip(*(c.tolist() for c in cols), strict=True))


def brute_force_candidates(points, w, k, align, gap):
    """Candidates from whole matrices: every strict minimum of every block, a <= b."""
    out = {}
    for a in range(len(points)):
        for b in range(a, len(points)):
            rms, theta, x0, z0 = distance_block(points[a], points[b], w, k, align=align)
            for i, j in zip(*find_local_minima(rms), strict=True):
                if a == b and j - i < gap:
                    continue
                out[(a, int(i), b, int(j))] = (rms[i, j], theta[i, j], x0[i, j], z0[i, j])
    return out


def angle_diff(a, b):
    return np.abs(np.angle(np.exp(1j * (np.asarray(a) - np.asarray(b)))))


# ---------------------------------------------------------------------------------------------
# The reference
# ---------------------------------------------------------------------------------------------


def test_rotation_convention():
    """+pi/2 about +Y by the right-hand rule takes +X to -Z and +Z to +X, then translates."""
    p = np.array([[1.0, 2.0, 0.0], [0.0, 0.0, 1.0]])
    moved = apply_alignment(p, math.pi / 2, 10.0, 20.0)
    np.testing.assert_allclose(moved, [[10.0, 2.0, 19.0], [11.0, 0.0, 20.0]], atol=1e-12)


def test_reference_recovers_a_known_alignment(clips, weights):
    """If B is A moved by T, the alignment mapping B back onto A is T's inverse, at rms 0."""
    pa = clips[0][20:40]
    phi, tx, tz = 0.7, 35.0, -12.0
    pb = apply_alignment(pa, phi, tx, tz)
    rms, theta, x0, z0 = reference_window_distance(pa, pb, 3, 3, weights, K)
    assert rms < 1e-9
    np.testing.assert_allclose((theta, x0, z0), inverse_alignment(phi, tx, tz), atol=1e-9)


def test_reference_is_the_minimum(clips, weights):
    """Dense theta sampling (with the optimal translation for each theta) then a 1-D refine
    never beats the closed form, and moving B by the returned alignment gives its rms."""
    rng = np.random.default_rng(1)
    wt = np.tile(weights, K)
    for _ in range(6):
        a, b = rng.integers(len(clips), size=2)
        i, j = rng.integers(clips[a].shape[0] - K + 1), rng.integers(clips[b].shape[0] - K + 1)
        pa, pb = clips[a][i : i + K].reshape(-1, 3), clips[b][j : j + K].reshape(-1, 3)

        def cost(theta, pa=pa, pb=pb):
            moved = apply_alignment(pb, theta, 0.0, 0.0)
            shift = (wt @ (pa - moved)) / wt.sum()  # optimal translation for this theta
            shift[1] = 0.0
            return float(wt @ np.sum((pa - moved - shift) ** 2, axis=1))

        grid = np.linspace(-math.pi, math.pi, 721)
        best = grid[np.argmin([cost(t) for t in grid])]
        refined = minimize_scalar(cost, bounds=(best - 0.01, best + 0.01), method="bounded",
                                  options={"xatol": 1e-12})
        brute = math.sqrt(refined.fun / wt.sum())
        rms, theta, x0, z0 = reference_window_distance(clips[a], clips[b], i, j, weights, K)
        assert rms <= brute * (1 + 1e-9) + 1e-9
        assert rms == pytest.approx(brute, rel=1e-6)
        moved = apply_alignment(pb, theta, x0, z0)
        assert math.sqrt(wt @ np.sum((pa - moved) ** 2, axis=1) / wt.sum()) == pytest.approx(rms)


def test_reverse_pair_has_the_inverse_alignment(clips, weights):
    fwd = reference_window_distance(clips[0], clips[2], 30, 55, weights, K)
    back = reference_window_distance(clips[2], clips[0], 55, 30, weights, K)
    assert back[0] == pytest.approx(fwd[0], rel=1e-12)
    np.testing.assert_allclose(back[1:], inverse_alignment(*fwd[1:]), atol=1e-9)
    assert angle_diff(inverse_alignment(*inverse_alignment(*fwd[1:]))[0], fwd[1]) < 1e-12


# ---------------------------------------------------------------------------------------------
# Fast path against the reference
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("align", [True, False])
def test_distance_block_matches_reference(clips, local_clips, weights, align):
    pts = clips if align else local_clips
    rms, theta, x0, z0 = distance_block(pts[0], pts[1], weights, K, align=align)
    rng = np.random.default_rng(2)
    rows, cols = rng.integers(rms.shape[0], size=40), rng.integers(rms.shape[1], size=40)
    for i, j in zip(rows, cols, strict=True):
        ref = reference_window_distance(pts[0], pts[1], i, j, weights, K, align=align)
        # the GEMM's operands are rounded to about 2**-22 of the points' extent (features.Grid)
        assert rms[i, j] == pytest.approx(ref[0], rel=1e-5, abs=1e-4)
        assert angle_diff(theta[i, j], ref[1]) < 1e-5
        np.testing.assert_allclose((x0[i, j], z0[i, j]), ref[2:], atol=1e-3)


@pytest.mark.parametrize("align", [True, False])
def test_scan_finds_exactly_the_block_minima(clips, local_clips, weights, align):
    """float64: the same candidates as whole matrices, with the reference's values."""
    pts = clips if align else local_clips
    expected = brute_force_candidates(pts, weights, K, align, gap=K)
    res = scan(pts, weights, K, align=align, tile=64)
    assert keys(res) == sorted(expected)
    assert res.n_minima == len(expected)
    for n in np.random.default_rng(3).choice(res.size, size=30, replace=False):
        a, i, b, j = keys(res)[n]
        ref = reference_window_distance(pts[a], pts[b], i, j, weights, K, align=align)
        assert res.pairs.rms[n] == pytest.approx(ref[0], rel=1e-5, abs=1e-4)
        assert angle_diff(res.pairs.theta[n], ref[1]) < 1e-5
        np.testing.assert_allclose((res.pairs.x0[n], res.pairs.z0[n]), ref[2:], atol=1e-3)


def test_the_gemm_is_exact_so_blas_cannot_round_it(clips, local_clips, weights):
    """Every GEMM operand is a whole number of grid units and every dot product stays below
    2**52 of them: BLAS's float64 product equals the integer one, whatever its kernel."""
    w = weights * np.linspace(0.3, 1.7, weights.size)  # uneven weights: rows and columns differ
    for pts, align in ((clips, True), (local_clips, False)):
        feat = window_features(pts, w, K, align)
        grid = exact_grid(pts, w, reference_point(pts), align)
        pairs = [(feat.fa, feat.fbt, grid.a, grid.b)]
        if align:
            pairs += [(feat.fa, feat.fbt2, grid.a, grid.b), (feat.fa3, feat.fbt3, grid.a3, grid.b3)]
        for rows, cols, sa, sb in pairs:
            ia, ib = rows * sa, cols * sb
            assert np.array_equal(ia, np.rint(ia)) and np.array_equal(ib, np.rint(ib))
            exact = ia.astype(np.int64) @ ib.astype(np.int64)  # numpy's integer matmul: no BLAS
            assert np.abs(ia).sum(axis=1).max() * np.abs(ib).max() < 2.0**53
            assert np.array_equal(rows @ cols, exact / (sa * sb))


def test_tile_size_does_not_change_the_candidates(clips, weights):
    runs = [scan(clips, weights, K, tile=t, oms_segment=15) for t in (64, 100, 2048)]
    for res in runs[:2]:
        assert keys(res) == keys(runs[2])
        assert np.array_equal(res.pairs.rms, runs[2].pairs.rms) and np.array_equal(res.oms, runs[2].oms)


def test_same_clip_pairs_and_gap(clips, weights):
    default = scan(clips, weights, K)
    near = scan(clips, weights, K, same_clip_gap=1)
    same = default.pairs.clip_a == default.pairs.clip_b
    assert (default.pairs.frame_a[same] + K <= default.pairs.frame_b[same]).all()
    assert (default.pairs.clip_a <= default.pairs.clip_b).all()
    extra = set(keys(near)) - set(keys(default))
    assert set(keys(default)) <= set(keys(near))
    assert extra and all(a == b and 0 < j - i < K for a, i, b, j in extra)


def test_keep_below_and_histogram(clips, weights):
    full = scan(clips, weights, K)
    cut = float(np.quantile(full.pairs.rms, 0.2))
    kept = scan(clips, weights, K, keep_below=cut)
    assert keys(kept) == [key for key, r in zip(keys(full), full.pairs.rms, strict=True) if r <= cut]
    assert kept.n_minima == full.n_minima == full.size  # the histogram counts all minima
    for q in (0.05, 0.5, 0.95):
        assert kept.minima_quantile(q) == pytest.approx(np.quantile(full.pairs.rms, q), rel=0.02)
    np.testing.assert_allclose(kept.minima_quantile([0.1, 0.9]), np.quantile(full.pairs.rms, [0.1, 0.9]),
                               rtol=0.02)
    nothing = scan(clips, weights, K, keep_below=0.0)
    assert nothing.size == 0 and nothing.n_minima == full.n_minima


def test_oms_matches_whole_matrices(clips, weights):
    s = 25
    res = scan(clips, weights, K, oms_segment=s, tile=64)
    n = len(clips)
    direct = np.zeros((n, n))
    for a in range(n):
        for b in range(n):
            rms = distance_block(clips[a], clips[b], weights, K)[0]
            direct[a, b] = np.mean([rms[u : u + s, v : v + s].min()
                                    for u in range(0, rms.shape[0], s) for v in range(0, rms.shape[1], s)])
    # atol: OMS(A, A) includes self-pairs D(i, i) = 0, where rms = sqrt(D / W) amplifies rounding
    np.testing.assert_allclose(res.oms, direct, rtol=1e-9, atol=1e-4)
    np.testing.assert_array_equal(res.oms, res.oms.T)


def test_windows_of_one_frame_and_clips_of_exactly_k_frames(clips, weights):
    """k = 1 has no straddling windows between clips; a clip of k frames has one window."""
    pts = [clips[0][:30], clips[1][:25], clips[2][:K]]
    for k, p in ((1, pts[:2]), (K, pts)):
        expected = brute_force_candidates(p, weights, k, True, gap=k)
        assert keys(scan(p, weights, k, tile=16)) == sorted(expected)


def test_progress_is_reported(clips, weights):
    calls = []
    scan(clips, weights, K, tile=128, progress=lambda done, total: calls.append((done, total)))
    total = calls[0][1]
    assert calls == [(d, total) for d in range(1, total + 1)] and total > 1


# ---------------------------------------------------------------------------------------------
# Local minima on hand-made surfaces
# ---------------------------------------------------------------------------------------------


def brute_minima(d):
    rows, cols = d.shape
    out = []
    for i in range(rows):
        for j in range(cols):
            nb = [d[i + di, j + dj] for di in (-1, 0, 1) for dj in (-1, 0, 1)
                  if (di or dj) and 0 <= i + di < rows and 0 <= j + dj < cols]
            if all(d[i, j] < v for v in nb) and np.isfinite(d[i, j]):
                out.append((i, j))
    return out


def test_minima_injected_into_a_smooth_surface():
    i, j = np.meshgrid(np.arange(40), np.arange(50), indexing="ij")
    d = 100.0 + 0.01 * (i - 20.0) ** 2 + 0.01 * (j - 25.0) ** 2  # one bowl, minimum (20, 25)
    for r, c in [(3, 4), (10, 40), (35, 7)]:
        d[r, c] -= 50.0
    d[0, 49] = 0.0  # a corner has three neighbours
    expected = [(0, 49), (3, 4), (10, 40), (20, 25), (35, 7)]
    assert sorted(zip(*find_local_minima(d), strict=True)) == expected


def test_minima_plateaus_ties_and_inf():
    d = np.full((6, 7), 5.0)
    assert find_local_minima(d)[0].size == 0  # plateau: nothing strict
    d[2, 2] = d[2, 3] = 1.0  # tied neighbours: neither is strict
    d[4, 5] = np.inf
    assert find_local_minima(d)[0].size == 0
    d[2, 3] = 0.5
    assert list(zip(*find_local_minima(d), strict=True)) == [(2, 3)]


@pytest.mark.parametrize("shape", [(1, 1), (1, 9), (9, 1), (17, 23)])
def test_minima_random_surfaces_match_brute_force(shape):
    rng = np.random.default_rng(shape[0] * 100 + shape[1])
    d = rng.integers(0, 6, size=shape).astype(float)  # many ties
    assert list(zip(*find_local_minima(d), strict=True)) == brute_minima(d)


# ---------------------------------------------------------------------------------------------
# Errors
# ---------------------------------------------------------------------------------------------


def test_errors(clips, weights):
    with pytest.raises(BuildError, match=r"clip 1 has 5 frames, fewer than the window of 10"):
        scan([clips[0], clips[1][:5]], weights, K)
    with pytest.raises(BuildError, match="joint weights"):
        scan(clips, weights[:-1], K)
    with pytest.raises(BuildError, match="joint weights"):
        distance_block(clips[0], clips[1], -weights, K)
    with pytest.raises(BuildError, match="window length"):
        scan(clips, weights, 0)
    with pytest.raises(BuildError, match=r"shape \(frames, joints, 3\)"):
        scan([clips[0][..., :2]], weights, K)
    bad = clips[0].copy()
    bad[3, 2, 1] = np.nan
    with pytest.raises(BuildError, match="clip 0: joint positions are not all finite"):
        scan([bad], weights, K)
    for kwargs in ({"same_clip_gap": 0}, {"tile": 1}, {"oms_segment": 0}, {"keep_below": -1.0}):
        with pytest.raises(BuildError):
            scan(clips, weights, K, **kwargs)


# ---------------------------------------------------------------------------------------------
# The full data set (skipped when ../shared is absent)
# ---------------------------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.skipif(not shared_files(), reason="the full data set in ../shared is absent")
def test_full_dataset_sample_matches_reference():
    """A slice of the full set (40 clips): the fast path's candidates have the reference's values."""
    pts = [mlmg.load_bvh(f).positions() for f in shared_files()[::4]]
    w = np.ones(pts[0].shape[1])
    res = scan(pts, w, K, keep_below=10.0, oms_segment=30)
    assert res.size > 1000 and (res.pairs.rms <= 10.0).all()
    assert res.oms.shape == (len(pts), len(pts)) and np.isfinite(res.oms).all()
    for n in np.random.default_rng(4).choice(res.size, size=200, replace=False):
        a, i, b, j = keys(res)[n]
        ref = reference_window_distance(pts[a], pts[b], i, j, w, K)
        assert res.pairs.rms[n] == pytest.approx(ref[0], rel=1e-5, abs=1e-4)
        assert angle_diff(res.pairs.theta[n], ref[1]) < 1e-5
