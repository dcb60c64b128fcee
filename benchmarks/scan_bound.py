"""How much of a layer's scan a lower bound on the distance could skip, at best, on a project.

    .venv/bin/python benchmarks/scan_bound.py PROJECT.toml [--pairs 4000] [--tile 2048]

A lower bound rules a window pair out when it exceeds the scan's bound (``keep_below``: twice
the ceiling in the automatic mode, for rough bridges). No bound is tighter than the distance
itself, so per layer this reports what the exact distance would rule out:

- on random window pairs (``--pairs`` per layer, :func:`reference_window_distance`), the share
  above ``keep_below`` and above the ceiling, and the same for a cheap bound: the first and last
  frames of the windows, each under its own best alignment (each frame's term of D is at least
  its own minimum over the alignment, so the sum of any frames' terms is at most D);
- from one scan of the layer with no budget: the share of window pairs in (clip, clip) blocks
  holding no local minimum under the bound (the block's smallest distance is a local minimum,
  so such a block is wholly above it: the most a block-level bound could skip), and the share
  of whole tiles made only of such blocks.

The OMS table is not counted: it needs every segment pair's minimum, under the bound or not.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


def _sampled(points, w, k, align, bound, ceiling, n, rng) -> dict:
    from mlmg.construct.distance import reference_window_distance

    lengths = np.array([p.shape[0] - k + 1 for p in points])
    cum = np.cumsum(lengths) / lengths.sum()
    exact, cheap = np.zeros(n), np.zeros(n)
    for s in range(n):
        a, b = np.searchsorted(cum, rng.random(2))
        i, j = rng.integers(lengths[a]), rng.integers(lengths[b])
        exact[s] = reference_window_distance(points[a], points[b], i, j, w, k, align)[0]
        ends = [reference_window_distance(points[a], points[b], i + t, j + t, w, 1, align)[0] for t in (0, k - 1)]
        cheap[s] = np.sqrt(sum(e * e for e in ends) / k)
    if not (cheap <= exact * (1 + 1e-9)).all():
        raise AssertionError("the two-frame bound exceeded the distance")
    return {
        "rms_quantiles_10_50_90_99": [round(float(q), 2) for q in np.quantile(exact, [0.1, 0.5, 0.9, 0.99])],
        "exact_above_bound": round(float((exact > bound).mean()), 4),
        "exact_above_ceiling": round(float((exact > ceiling).mean()), 4),
        "two_frames_above_bound": round(float((cheap > bound).mean()), 4),
        "two_frames_above_ceiling": round(float((cheap > ceiling).mean()), 4),
    }


def _blocks(points, w, k, align, bound, tile, options) -> dict:
    from mlmg.construct.distance import scan
    from mlmg.construct.distance.blocks import plan_blocks, plan_tiles

    res = scan(points, w, k, align=align, keep_below=bound, tile=tile,
               **{key: options[key] for key in ("allowed", "clip_ids", "executor")})
    n = len(points)
    near = np.zeros((n, n), dtype=bool)
    near[res.pairs.clip_a, res.pairs.clip_b] = True
    near |= near.T | np.eye(n, dtype=bool)  # a clip against itself is near at its diagonal
    n_w = np.array([p.shape[0] - k + 1 for p in points], dtype=np.float64)
    pairs = np.outer(n_w, n_w)
    blocks = plan_blocks(options["clip_ids"], n_w.astype(np.int64), tile, None)
    members = [sorted({p.clip for p in b.pieces}) for b in blocks]
    tiles = plan_tiles(blocks)
    skipped = sum(not near[np.ix_(members[i], members[j])].any() for i, j in tiles)
    return {
        "window_pairs_in_blocks_above_bound": round(float(pairs[~near].sum() / pairs.sum()), 4),
        "tiles_above_bound": round(skipped / len(tiles), 4),
        "tiles": len(tiles),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("project", type=Path)
    parser.add_argument("--pairs", type=int, default=4000, help="random window pairs per layer")
    parser.add_argument("--tile", type=int, default=2048)
    args = parser.parse_args()

    from mlmg.construct.layers import _layer_clouds
    from mlmg.construct.plan import scan_options
    from mlmg.construct.threshold import ThresholdRule, figure_height
    from mlmg.motion.clip import cloud_mask
    from mlmg.project import load_project

    project = load_project(args.project)
    clouds, positions = _layer_clouds(project)
    height = figure_height(project, positions)
    k = project.frames.window
    rng = np.random.default_rng(0)
    report = {"project": str(args.project), "frames": int(sum(c.n_frames for c in project.clips)), "layers": {}}
    for li, layer in enumerate(project.layers):
        rule = ThresholdRule.of_layer(project, li, height)
        if rule.keep_below is None:
            continue
        members = project.members(li)
        points = [clouds[li][c] for c in members]
        w = project.weights[li][cloud_mask(project.skeleton, layer)]
        align = project.parents[li] < 0
        t0 = time.perf_counter()
        row = {"joints": int(w.size), "align": align, "ceiling": round(rule.ceiling, 2),
               "bound": round(rule.keep_below, 2)}
        row |= _sampled(points, w, k, align, rule.keep_below, rule.ceiling, args.pairs, rng)
        row |= _blocks(points, w, k, align, rule.keep_below, args.tile, scan_options(project, li, members))
        row["seconds"] = round(time.perf_counter() - t0, 1)
        report["layers"][layer.name] = row
        print(layer.name, json.dumps(row), flush=True)
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
