"""Benchmark the windowed point-cloud distance scan on the full data set.

    .venv/bin/python benchmarks/build_distance.py [--data DIR] [--k 10] [--tile 2048]

Loads every BVH in DIR (default ../shared/data/bandai-namco-1/data), full-body world positions,
uniform weights, and reports: the scan's seconds (BVH loading and numba compile excluded; the
compile is timed on its own, with a fresh numba cache unless --warm-cache), window pairs per
second, GEMM GFLOP/s against a plain numpy float64 matmul of the same shape (the scan's GEMMs
are exact float64) timed in this run, peak RSS, minima found, the reference's pairs per second
on a random sample of minima (so the speed-up is a ratio from one run) and the largest
difference between the two on that sample.
Prints a table, then the same numbers as JSON.

    .venv/bin/python benchmarks/build_distance.py --project PROJECT.toml [--every 6] [--tile 2048]

instead scans each layer of a project as `mlmg build` does (its points, weights, bound, budget
and OMS; every ``--every``-th clip of it), and reports per layer the nanoseconds per window pair
and core: of the GEMM and kernel (the workers' thread CPU time) and of the whole scan (the
process's CPU time, the tiles' bookkeeping and the budget store included), and a digest of the
scan's result (the same on any CPU, tile size and executor).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DEFAULT_DATA = REPO.parent / "shared" / "data" / "bandai-namco-1" / "data"


def matmul_gflops(shape_a: tuple[int, int], shape_b: tuple[int, int], seconds: float = 0.5) -> float:
    """float64 GFLOP/s of numpy's matmul on these shapes, with numpy's default threading."""
    import numpy as np

    rng = np.random.default_rng(0)
    a = rng.standard_normal(shape_a, dtype=np.float64)
    b = rng.standard_normal(shape_b, dtype=np.float64)
    out = np.empty((shape_a[0], shape_b[1]), dtype=np.float64)
    np.matmul(a, b, out=out)
    runs, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        np.matmul(a, b, out=out)
        runs += 1
    return 2.0 * shape_a[0] * shape_a[1] * shape_b[1] * runs / (time.perf_counter() - start) / 1e9


def _subset(project: Path, every: int, tile: int) -> Path:
    """A temporary copy of the project with every ``every``-th clip and this tile size."""
    import tomllib

    import tomli_w

    config = tomllib.loads(project.read_text())
    config["clip_dir"] = str((project.parent / config.get("clip_dir", ".")).resolve())
    config["clips"] = config["clips"][::every]
    config.setdefault("build", {})["tile"] = tile
    out = Path(tempfile.mkdtemp(prefix="mlmg-bench-")) / project.name
    out.write_bytes(tomli_w.dumps(config).encode("utf-8"))
    return out


def layer_scans(project_file: Path, every: int, tile: int) -> dict:
    """Each layer's scan of a project, as the build runs it: ns per window pair and core."""
    import hashlib

    import numpy as np

    from mlmg.construct.layers import _layer_clouds, _scan_layer
    from mlmg.construct.threshold import ThresholdRule, figure_height
    from mlmg.project import load_project

    project = load_project(_subset(project_file, every, tile))
    clouds, positions = _layer_clouds(project)
    height = figure_height(project, positions)
    report = {"project": str(project_file), "every": every, "clips": len(project.clips),
              "frames": int(sum(c.n_frames for c in project.clips)), "tile": tile, "layers": {}}
    for li, layer in enumerate(project.layers):
        members = project.members(li)
        points = [clouds[li][c] for c in members]
        rule = ThresholdRule.of_layer(project, li, height)
        _scan_layer(project, li, members[:3], points[:3], rule.keep_below, None, None, None)  # compiles
        cpu = time.process_time()
        res = _scan_layer(project, li, members, points, rule.keep_below, None, None, None)
        cpu = time.process_time() - cpu
        pairs = res.stats["pairs"]
        digest = hashlib.sha256()
        for a in (*vars(res.pairs).values(), res.oms, res.hist_counts, res.direction):
            digest.update(np.ascontiguousarray(a).tobytes())
        report["layers"][layer.name] = {
            "window_pairs": int(pairs),
            "gemm_ns": round(res.timings["gemm"] / pairs * 1e9, 2),
            "kernel_ns": round(res.timings["kernel"] / pairs * 1e9, 2),
            "process_cpu_ns": round(cpu / pairs * 1e9, 2),
            "wall_s": round(res.timings["total"], 1),
            "candidates": res.size,
            "store_dropped_on_arrival": int(res.stats.get("dropped", 0)),
            "digest": digest.hexdigest()[:16],
        }
        print(layer.name, json.dumps(report["layers"][layer.name]), flush=True)
    report["load_average"] = os.getloadavg()
    return report


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA)
    parser.add_argument("--k", type=int, default=10)
    parser.add_argument("--tile", type=int, default=2048)
    parser.add_argument("--sample", type=int, default=2000, help="minima checked against the reference")
    parser.add_argument("--oms-segment", type=int, default=30, help="segment of the extra OMS run")
    parser.add_argument("--warm-cache", action="store_true", help="use numba's on-disk cache")
    parser.add_argument("--project", type=Path, help="scan each layer of this project instead")
    parser.add_argument("--every", type=int, default=1, help="with --project: every n-th clip")
    args = parser.parse_args()
    if args.project is not None:
        print(json.dumps(layer_scans(args.project, args.every, args.tile), indent=2))
        return 0
    if not args.warm_cache:
        os.environ["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(prefix="mlmg-bench-numba-")

    import numba
    import numpy as np

    import mlmg
    from mlmg.construct import distance
    from mlmg.construct.distance.tile import STRIP_ROWS
    from mlmg.construct.executors import blas_single_threaded

    files = sorted(args.data.glob("*.bvh"))
    if not files:
        print(f"no BVH files in {args.data}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    points = [mlmg.load_bvh(f).positions() for f in files]
    t_load = time.perf_counter() - t0
    w = np.ones(points[0].shape[1])
    n_joints = w.size

    t0 = time.perf_counter()
    tiny = [np.random.default_rng(0).standard_normal((3 * args.k, n_joints, 3)) for _ in range(2)]
    distance.scan(tiny, w, args.k, oms_segment=args.k)
    t_compile = time.perf_counter() - t0

    res = distance.scan(points, w, args.k, tile=args.tile)
    seconds = res.timings["total"]
    with_oms = distance.scan(points, w, args.k, tile=args.tile, oms_segment=args.oms_segment)
    peak_rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024

    threads = int(res.stats["threads"])
    gemm_wall = res.timings["gemm"] / threads  # thread-seconds spread over the workers
    strip = (STRIP_ROWS, 2 * n_joints), (2 * n_joints, -(-(args.tile + args.k) // 64) * 64)  # one tile GEMM
    numpy_gflops = matmul_gflops(*strip)
    with blas_single_threaded():
        numpy_gflops_1 = matmul_gflops(*strip)

    rng = np.random.default_rng(0)
    pick = rng.choice(res.size, size=min(args.sample, res.size), replace=False)
    t0 = time.perf_counter()
    ref = np.array([
        distance.reference_window_distance(points[res.pairs.clip_a[n]], points[res.pairs.clip_b[n]],
                                           res.pairs.frame_a[n], res.pairs.frame_b[n], w, args.k)
        for n in pick
    ])
    ref_pairs_per_s = pick.size / (time.perf_counter() - t0)
    rel_err = np.abs(res.pairs.rms[pick] - ref[:, 0]) / np.maximum(ref[:, 0], 1e-12)
    theta_err = np.abs(np.angle(np.exp(1j * (res.pairs.theta[pick] - ref[:, 1]))))
    pairs_per_s = res.stats["pairs"] / seconds

    report = {
        "clips": len(points),
        "frames": int(sum(p.shape[0] for p in points)),
        "joints": n_joints,
        "k": args.k,
        "tile": args.tile,
        "threads": threads,
        "window_pairs": int(res.stats["pairs"]),
        "bvh_load_s": round(t_load, 3),
        "numba_compile_s": round(t_compile, 3),
        "scan_s": round(seconds, 3),
        "scan_stages_s": {key: round(v, 3) for key, v in res.timings.items()},
        "scan_with_oms_s": round(with_oms.timings["total"], 3),
        "pairs_per_s": round(pairs_per_s),
        "gemm_gflops": round(res.stats["gemm_flops"] / gemm_wall / 1e9, 1),
        "numpy_matmul_gflops": round(numpy_gflops, 1),
        "numpy_matmul_1thread_gflops": round(numpy_gflops_1, 1),
        "peak_rss_mb": round(peak_rss_mb, 1),
        "minima": res.n_minima,
        "minima_rms_quantiles_5_50_95": [round(v, 3) for v in res.minima_quantile([0.05, 0.5, 0.95])],
        "reference_pairs_per_s": round(ref_pairs_per_s),
        "speedup_vs_reference": round(pairs_per_s / ref_pairs_per_s),
        "check_sample": int(pick.size),
        "check_max_rel_rms_err": float(rel_err.max()),
        "check_max_theta_err": float(theta_err.max()),
        "numba": numba.__version__,
        "numpy": np.__version__,
    }
    print_table(report)
    print(json.dumps(report, indent=2))
    return 0


def print_table(report: dict) -> None:
    rows = [(key, json.dumps(v) if isinstance(v, dict | list) else str(v)) for key, v in report.items()]
    try:
        from rich.console import Console
        from rich.table import Table
    except ImportError:
        width = max(len(key) for key, _ in rows)
        for key, value in rows:
            print(f"{key:<{width}}  {value}")
        return
    table = Table(title="mlmg distance scan")
    table.add_column("measure")
    table.add_column("value", justify="right")
    for key, value in rows:
        table.add_row(key, value)
    Console().print(table)


if __name__ == "__main__":
    sys.exit(main())
