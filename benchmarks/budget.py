"""What the transition budget costs: the same library built with the default budget and with
none (every candidate kept), for the bundled sample, its 120 fps resample and, when present, the
full ../shared library.

Per layer: transitions kept (and per second of motion), clips kept and share of frames kept, and
the latency the graph allows: motion seconds from a random frame to the first frame of each other
kept clip, by the shortest path over playback and transitions (Dijkstra, transitions costing
their blend time only), median and p90 over 300 random start frames x every target clip. This
is the graph's own bound on how soon a request can be answered, the same for any library (no
tags or script needed). Prints JSON and a table.

    python benchmarks/budget.py [--folder ../shared/data/bandai-namco-1/data] [--no-120]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
from connectivity import project_file, resampled_folder
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from mlmg.construct.layers import build_multilayer
from mlmg.project import load_project
from mlmg.runtime.search import LayerSearch

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "data" / "bandai-namco-1" / "data"
NO_BUDGET = {"transitions_per_clip": 0, "transitions_per_span": 0}
STARTS = 300


def reach_seconds(lg, fps: float, rng: np.random.Generator) -> np.ndarray:
    """Seconds of motion from random start nodes to each other kept clip (start x clip)."""
    graph = lg.graph
    search = LayerSearch(graph, fps)
    weights = np.full(search.indices.size, graph.window / fps)
    play = search.edge < 0
    src = search.edge_from[play]
    weights[play] = (graph.node_frame[search.indices[play]] - graph.node_frame[src]) / fps
    n = graph.n_nodes
    matrix = csr_matrix((np.maximum(weights, 1e-9), search.indices, search.indptr), shape=(n, n))
    starts = rng.choice(n, size=min(STARTS, n), replace=False)
    dist = dijkstra(matrix, indices=starts)
    clips = graph.clips_present()
    first = np.searchsorted(graph.node_clip, clips)
    last = np.searchsorted(graph.node_clip, clips, side="right")
    to_clip = np.stack([dist[:, a:b].min(axis=1) for a, b in zip(first, last, strict=True)], axis=1)
    own = graph.node_clip[starts][:, None] == clips[None, :]
    return to_clip[~own]


def build_rows(folder: Path, work: Path, build: dict) -> tuple[list[dict], float]:
    config = project_file(folder, work, build)
    t0 = time.perf_counter()
    graph = build_multilayer(load_project(config))
    seconds = time.perf_counter() - t0
    rows = []
    for lg in graph.layers:
        held = np.flatnonzero(lg.graph.after.coverage > 0)
        lengths = lg.graph.clip_lengths
        reach = reach_seconds(lg, graph.fps, np.random.default_rng(0))
        rows.append({
            "layer": lg.name,
            "transitions": int(lg.graph.transitions.size),
            "per_second": round(lg.graph.transitions.size / (lengths[lg.members].sum() / graph.fps), 1),
            "clips": int(held.size),
            "members": int(lg.members.size),
            "frames_share": round(float(lengths[held].sum() / lengths[lg.members].sum()), 4),
            "reach_median_s": round(float(np.median(reach)), 3),
            "reach_p90_s": round(float(np.percentile(reach, 90)), 3),
            "unreachable": int(np.isinf(reach).sum()),
        })
    return rows, seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--folder", type=Path, action="append", help="BVH folders (default: sample, ../shared)")
    parser.add_argument("--no-120", action="store_true", help="skip the 120 fps resample of the first folder")
    args = parser.parse_args()
    folders = args.folder or [REPO / "data" / "bandai-namco-1"] + ([SHARED] if SHARED.is_dir() else [])
    result = []
    with tempfile.TemporaryDirectory(prefix="mlmg-budget-") as tmp:
        libraries = [(f.parent.name if f.name == "data" else f.name, f) for f in folders]
        if not args.no_120:
            libraries.insert(1, (f"{folders[0].name} @120fps", resampled_folder(folders[0], Path(tmp), 120.0)))
        for name, folder in libraries:
            for label, build in (("default budget", {}), ("no budget", NO_BUDGET)):
                work = Path(tempfile.mkdtemp(dir=tmp))
                rows, seconds = build_rows(folder, work, build)
                result.append({"library": name, "budget": label, "build_s": round(seconds, 2), "layers": rows})
    print(json.dumps(result, indent=1))
    print(f"\n{'library':<26} {'budget':<15} {'build s':>7} {'layer':<11} {'trans':>7} {'per s':>6} "
          f"{'clips':>7} {'frames':>6} {'reach med':>9} {'p90':>6}")
    for r in result:
        for row in r["layers"]:
            print(f"{r['library']:<26} {r['budget']:<15} {r['build_s']:>7.1f} {row['layer']:<11} "
                  f"{row['transitions']:>7} {row['per_second']:>6.1f} {row['clips']:>3}/{row['members']:<3} "
                  f"{row['frames_share']:>6.3f} {row['reach_median_s']:>9.2f} {row['reach_p90_s']:>6.2f}")


if __name__ == "__main__":
    main()
