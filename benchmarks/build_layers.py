"""Benchmark the four-layer build of the whole data set, stage by stage.

    .venv/bin/python benchmarks/build_layers.py [--data DIR] [--cold-cache] [--profile N]

Writes a temporary project config listing every BVH in DIR (default
../shared/data/bandai-namco-1/data): layers Full-Body (joint_Root), Upper-Body (Spine), Left-Arm
(Shoulder_L), Right-Arm (Shoulder_R), uniform weights, window 10, OMS segment 10, thresholds 8 /
8 / 6 / 6 as in examples/bandai.toml. Then times loading, the build (forward kinematics once;
per layer: points, distance pass with OMS, candidates, SCC and shortest paths) and saving, and
reports peak RSS after each phase and the graph sizes per layer.

Against what yardstick: the reference per-pair distance is far too slow for a whole build, so the
run reports its window pairs per second on a random sample (speed-up is a ratio from one run),
next to the machine's numpy float64 matmul GFLOP/s (a large square product, and one with the
skinny inner dimension of the build's GEMMs) and the build's window pairs per second and nominal
GFLOP/s (6 N^2 J / 2 flops per layer, docs/architecture.md "Distance", upper triangle). The numba kernels
are compiled before the timed build (on-disk cache; --cold-cache times a fresh compile on its own).
Prints a table, then the same numbers as JSON. Goals (issue 4): load + build + save at most 60 s,
peak RSS at most 3 GB; exit status 1 when one is missed, 2 when the data set is absent.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import os
import pstats
import resource
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from mlmg.project import Project

REPO = Path(__file__).resolve().parents[1]
DEFAULT_DATA = REPO.parent / "shared" / "data" / "bandai-namco-1" / "data"
LAYERS = [
    ("Full-Body", "joint_Root", None),
    ("Upper-Body", "Spine", 8.0),
    ("Left-Arm", "Shoulder_L", 6.0),
    ("Right-Arm", "Shoulder_R", 6.0),
]
GOAL_SECONDS = 60.0
GOAL_RSS_MB = 3072.0


def peak_rss_mb() -> float:
    """Peak resident set size of this process so far (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def write_config(files: list[Path], folder: Path) -> Path:
    """The benchmark's project config: all clips, the four layers, bandai.toml's thresholds."""
    import tomli_w

    layers = []
    for name, root, threshold in LAYERS:
        layer = {"name": name, "root": root}
        if threshold is not None:
            layer["threshold"] = threshold
        layers.append(layer)
    config = {
        "name": "bandai-all",
        "clip_dir": str(files[0].parent.resolve()),
        "build": {"window": 10, "threshold": 8.0, "oms_segment": 10},
        "layers": layers,
        "clips": [{"file": f.name, "name": f.stem} for f in files],
    }
    path = folder / "bench.toml"
    path.write_bytes(tomli_w.dumps(config).encode("utf-8"))
    return path


def matmul_gflops(m: int, k: int, n: int, seconds: float = 0.5) -> float:
    """float64 GFLOP/s of numpy's matmul (m x k) @ (k x n) with numpy's default threading."""
    import numpy as np

    rng = np.random.default_rng(0)
    a = rng.standard_normal((m, k), dtype=np.float64)
    b = rng.standard_normal((k, n), dtype=np.float64)
    out = np.empty((m, n), dtype=np.float64)
    np.matmul(a, b, out=out)
    runs, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        np.matmul(a, b, out=out)
        runs += 1
    return 2.0 * m * k * n * runs / (time.perf_counter() - start) / 1e9


def warm_up_kernels() -> float:
    """Seconds to compile (or load from numba's cache) the distance kernels on a tiny input."""
    import numpy as np

    from mlmg.construct.distance import scan

    t0 = time.perf_counter()
    rng = np.random.default_rng(0)
    tiny = [rng.standard_normal((30, 4, 3)) for _ in range(2)]
    for align in (True, False):
        scan(tiny, np.ones(4), 10, align=align, oms_segment=10)
    return time.perf_counter() - t0


def reference_pairs_per_s(project: Project, layer_index: int, sample: int = 2000) -> float:
    """Window pairs per second of the direct per-pair formula on random pairs of one layer."""
    import numpy as np

    from mlmg.construct.distance import reference_window_distance
    from mlmg.motion.clip import cloud_mask, layer_points

    layer = project.layers[layer_index]
    k = project.frames.window
    rng = np.random.default_rng(0)
    clips = rng.choice(len(project.clips), size=12, replace=False)
    points = {int(c): layer_points(*project.clips[c].global_transforms(), project.skeleton, layer) for c in clips}
    w = project.weights[layer_index][cloud_mask(project.skeleton, layer)]
    align = project.parents[layer_index] < 0
    picks = []
    for _ in range(sample):
        a, b = (int(c) for c in rng.choice(clips, 2))
        picks.append(
            (points[a], points[b], int(rng.integers(len(points[a]) - k + 1)), int(rng.integers(len(points[b]) - k + 1)))
        )
    t0 = time.perf_counter()
    for pa, pb, i, j in picks:
        reference_window_distance(pa, pb, i, j, w, k, align=align)
    return sample / (time.perf_counter() - t0)


def run(data: Path, workdir: Path, profile: cProfile.Profile | None) -> dict:
    import numba
    import numpy as np

    from mlmg.construct.layers import build_multilayer
    from mlmg.graph.store import save_graph
    from mlmg.motion.clip import cloud_mask
    from mlmg.project import load_project

    files = sorted(data.glob("*.bvh"))
    config = write_config(files, workdir)
    warm_s = warm_up_kernels()
    rss = {"start": peak_rss_mb()}

    if profile is not None:
        profile.enable()
    t0 = time.perf_counter()
    project = load_project(config)
    t_load = time.perf_counter() - t0
    rss["after_load"] = peak_rss_mb()
    t0 = time.perf_counter()
    graph = build_multilayer(project)
    t_build = time.perf_counter() - t0
    rss["after_build"] = peak_rss_mb()
    t0 = time.perf_counter()
    size = save_graph(graph, workdir / "bench.mlmg")
    t_save = time.perf_counter() - t0
    if profile is not None:
        profile.disable()
    rss["after_save"] = peak_rss_mb()

    k = project.frames.window
    info = graph.build_info
    layers = {}
    profile = info["profile"]
    for li, lg in enumerate(graph.layers):
        stages = {p.phase: p.seconds for p in profile.phases if p.layer == lg.name}
        windows = sum(project.clips[c].n_frames - k + 1 for c in lg.members)
        frames = sum(project.clips[c].n_frames for c in lg.members)
        joints = int(cloud_mask(project.skeleton, project.layers[li]).sum())
        pairs = windows * (windows + 1) / 2
        b, a = lg.graph.before, lg.graph.after
        layers[lg.name] = {
            "joints": joints,
            "threshold": lg.threshold,
            "seconds": round(sum(stages.values()), 3),
            "stages_s": {key: round(v, 3) for key, v in stages.items()},
            "window_pairs": int(pairs),
            "pairs_per_s": round(pairs / stages["scan"]),
            "nominal_gflops": round(3.0 * frames**2 * joints / stages["scan"] / 1e9, 1),
            "nodes": [b.nodes, a.nodes],
            "transitions": [b.transition_edges, a.transition_edges],
            "clips": [b.clips, a.clips],
            "motion_level_edges": int(np.isfinite(lg.level.cost).sum()),
        }
    total = t_load + t_build + t_save
    pairs_per_s = sum(v["window_pairs"] for v in layers.values()) / sum(
        info["layers"][name]["distance"] for name in layers
    )
    ref = reference_pairs_per_s(project, project.root_layer)
    skinny = 2 * layers["Full-Body"]["joints"]
    return {
        "clips": len(files),
        "frames": info["frames"],
        "layers": len(layers),
        "window": k,
        "threads": numba.get_num_threads(),
        "cpus": os.cpu_count(),
        "numba_warmup_s": round(warm_s, 3),
        "load_s": round(t_load, 3),
        "fk_s": round(sum(p.seconds for p in profile.phases if p.phase == "forward kinematics"), 3),
        "plausibility_s": round(sum(p.seconds for p in profile.phases if p.phase == "plausibility"), 3),
        "build_s": round(t_build, 3),
        "save_s": round(t_save, 3),
        "total_s": round(total, 3),
        "file_mb": round(size / 1e6, 2),
        "peak_rss_mb": round(rss["after_save"], 1),
        "peak_rss_mb_by_phase": {key: round(v, 1) for key, v in rss.items()},
        "per_layer": layers,
        "build_pairs_per_s": round(pairs_per_s),
        "reference_pairs_per_s": round(ref),
        "speedup_vs_reference": round(pairs_per_s / ref),
        "numpy_matmul_gflops_square_2048": round(matmul_gflops(2048, 2048, 2048), 1),
        f"numpy_matmul_gflops_inner_{skinny}": round(matmul_gflops(2048, skinny, 2048), 1),
        "goal_total_s": GOAL_SECONDS,
        "goal_peak_rss_mb": GOAL_RSS_MB,
        "goals_met": bool(total <= GOAL_SECONDS and rss["after_save"] <= GOAL_RSS_MB),
    }


def print_table(report: dict) -> None:
    """Two plain tables: the run's totals, then one row per layer."""
    flat = {key: v for key, v in report.items() if key != "per_layer"}
    width = max(len(key) for key in flat)
    for key, value in flat.items():
        print(f"{key:<{width}}  {json.dumps(value) if isinstance(value, dict) else value}")
    print()
    stages = ["points", "distance", "threshold", "bridges", "scc_and_paths", "diagnostics"]
    head = ["layer", "joints", "thr", *stages, "layer_s", "Mpairs/s", "GFLOP/s", "nodes", "transitions", "clips"]
    rows = [head]
    for name, v in report["per_layer"].items():
        rows.append(
            [
                name,
                str(v["joints"]),
                f"{v['threshold']:g}",
                *(f"{v['stages_s'][s]:.3f}" for s in stages),
                f"{v['seconds']:.3f}",
                f"{v['pairs_per_s'] / 1e6:.1f}",
                f"{v['nominal_gflops']:.1f}",
                "{}->{}".format(*v["nodes"]),
                "{}->{}".format(*v["transitions"]),
                "{}->{}".format(*v["clips"]),
            ]
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    for r in rows:
        print(
            "  ".join(cell.rjust(w) if i else cell.ljust(w) for i, (cell, w) in enumerate(zip(r, widths, strict=True)))
        )
    print()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA, help="folder of the data set's BVH files")
    parser.add_argument("--cold-cache", action="store_true", help="compile the numba kernels afresh (timed apart)")
    parser.add_argument("--profile", type=int, metavar="N", default=0, help="print the top N functions by cProfile")
    args = parser.parse_args()
    files = sorted(args.data.glob("*.bvh")) if args.data.is_dir() else []
    if not files:
        print(
            f"no BVH files in {args.data}: this benchmark needs the shared Bandai-Namco data set "
            "(../shared/data/bandai-namco-1/data next to the repository, or --data DIR)",
            file=sys.stderr,
        )
        return 2
    if args.cold_cache:
        os.environ["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(prefix="mlmg-bench-numba-")
    profile = cProfile.Profile() if args.profile else None
    with tempfile.TemporaryDirectory(prefix="mlmg-bench-") as workdir:
        report = run(args.data, Path(workdir), profile)
    print_table(report)
    if profile is not None:
        out = io.StringIO()
        pstats.Stats(profile, stream=out).sort_stats("cumulative").print_stats(args.profile)
        print(out.getvalue(), file=sys.stderr)
    print(json.dumps(report, indent=2))
    return 0 if report["goals_met"] else 1


if __name__ == "__main__":
    sys.exit(main())
