"""Connectivity and transition quality per layer: the automatic threshold (with its bridges)
against fixed thresholds and the 2 % quantile, on the bundled sample and a 120 fps resample of it.

    .venv/bin/python benchmarks/connectivity.py [--data DIR] [--no-120] [--no-reference]

The project is what `mlmg init` writes for DIR (default: the bundled sample clips), with no edits
but the threshold under test: "auto" (the default: smallest threshold keeping 95 % of the clips
and frames, ceiling 15 % of the figure's height, then bridges), "auto 80 %" (the same with
coverage = 0.8, for the trade-off), fixed 4 / 8 / 16 and threshold_quantile = 0.02. Per layer:
clips kept, share of frames of the kept clips, transitions, their RMS (mean, p95, max), bridges.
The 120 fps rows resample every clip (slerp) into BVH files first, so the build reads them as a
user's capture. The reference is the exact search done the plain way: probing every candidate
from the smallest up until the target holds (one SCC per candidate), against the bisection;
both must give the same threshold. Last, the automatic builds at 30 and 120 fps side by side:
thresholds, clips kept, and how many transitions match within one 30 fps frame. Prints a table,
then the same numbers as JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import tomli_w

from mlmg.construct.candidates import Candidates
from mlmg.construct.coverage import Connector, Layout
from mlmg.construct.distance import scan
from mlmg.construct.layers import build_multilayer
from mlmg.construct.threshold import choose_threshold, covering
from mlmg.graph.compare import blend_times, share_matched
from mlmg.motion.bvh import load_bvhs, save_bvh
from mlmg.motion.clip import cloud_mask, layer_points
from mlmg.motion.resample import resample
from mlmg.project import load_project
from mlmg.project.init import write_default_config

REPO = Path(__file__).resolve().parents[1]
METHODS: dict[str, dict] = {
    "auto": {},
    "auto 80%": {"coverage": 0.8},
    "fixed 4": {"threshold": 4.0},
    "fixed 8": {"threshold": 8.0},
    "fixed 16": {"threshold": 16.0},
    "quantile 2%": {"threshold_quantile": 0.02},
}


def project_file(folder: Path, work: Path, build: dict) -> Path:
    """`mlmg init`'s config for ``folder`` with the [build] keys of one method."""
    path = work / "init.toml"
    [(_, config, _)] = write_default_config(folder, path, overwrite=True)
    config["build"].update(build)
    out = work / "project.toml"
    config["clip_dir"] = str(folder.resolve())
    out.write_bytes(tomli_w.dumps(config).encode("utf-8"))
    return out


def layer_rows(config: Path, graphs: dict | None = None) -> list[dict]:
    graph = build_multilayer(load_project(config))
    if graphs is not None:
        graphs[config.parent.name] = graph
    rows = []
    for lg in graph.layers:
        t = lg.graph.transitions
        held = np.flatnonzero(lg.graph.after.coverage > 0)
        lengths = lg.graph.clip_lengths
        rows.append(
            {
                "layer": lg.name,
                "threshold": round(lg.threshold, 3),
                "clips": int(held.size),
                "members": int(lg.members.size),
                "frames_share": round(float(lengths[held].sum() / lengths[lg.members].sum()), 4),
                "transitions": int(t.size),
                "rms_mean": round(float(t.rms.mean()), 3),
                "rms_p95": round(float(np.percentile(t.rms, 95)), 3),
                "rms_max": round(float(t.rms.max()), 3),
                "bridges": len(lg.connectivity.bridges),
                "ceiling": round(lg.connectivity.ceiling, 3),
            }
        )
    return rows


def resampled_folder(folder: Path, work: Path, fps: float) -> Path:
    out = work / f"at-{fps:g}fps"
    out.mkdir()
    files = sorted(folder.glob("*.bvh"))
    for f, clip in zip(files, load_bvhs(files), strict=True):
        save_bvh(resample(clip, fps), out / f.name)
    return out


def search_against_reference(config: Path) -> list[dict]:
    """Per layer: the bisection's threshold and time, and the plain upward sweep's."""
    project = load_project(config)
    k = project.frames.window
    lengths = np.array([c.n_frames for c in project.clips])
    transforms = [c.global_transforms() for c in project.clips]
    rows = []
    graph = build_multilayer(project)
    for li, layer in enumerate(project.layers):
        members = project.members(li)
        points = [layer_points(*transforms[c], project.skeleton, layer) for c in members]
        ceiling = graph.layers[li].connectivity.ceiling
        weights = project.weights[li][cloud_mask(project.skeleton, layer)]
        r = scan(points, weights, k, align=project.parents[li] < 0, keep_below=ceiling)
        cands = Candidates.from_pairs(
            r.pairs.in_clips(members),
            allowed=project.allowed_pairs(li), rule_limit=project.pair_thresholds(li, np.nan),
        )  # fmt: skip
        conn = Connector(cands, Layout(members, lengths, k))
        coverage = project.config.build.coverage
        t0 = time.perf_counter()
        fast, m_fast = choose_threshold(conn, coverage, ceiling)
        t1 = time.perf_counter()
        need = covering(int(np.ceil(coverage * members.size - 1e-9)), coverage * conn.layout.n_frames)
        top = conn.count_below(ceiling)
        m = 1
        while m < top and not need(conn.at(m)):
            m += 1
        t2 = time.perf_counter()
        rows.append(
            {
                "layer": layer.name,
                "bisection_threshold": round(fast, 4),
                "bisection_seconds": round(t1 - t0, 4),
                "sweep_threshold": round(float(conn.sorted_rms[m - 1]), 4),
                "sweep_seconds": round(t2 - t1, 3),
                "sweep_probes": m,
                "same": bool(m == m_fast),
            }
        )
    return rows


def compare_rates(low, high) -> list[dict]:  # noqa: ANN001 - the two MultiLayerGraphs
    """Per layer: the automatic threshold at both rates and the share of either build's
    transitions the other has within one 30 fps frame (times at the windows' middles)."""
    rows = []
    for a, b in zip(low.layers, high.layers, strict=True):
        ta, tb = blend_times(low, a), blend_times(high, b)
        rows.append(
            {
                "layer": a.name,
                "threshold_30": round(a.threshold, 3),
                "threshold_120": round(b.threshold, 3),
                "same_clips": bool(np.array_equal(a.graph.after.coverage > 0, b.graph.after.coverage > 0)),
                "matched_30_in_120": round(share_matched(ta, tb, 1 / 30 + 1e-6), 3),
                "matched_120_in_30": round(share_matched(tb, ta, 1 / 30 + 1e-6), 3),
            }
        )
    return rows


def print_table(results: dict) -> None:
    head = f"{'data':<12} {'method':<12} {'layer':<11} {'thr':>6} {'clips':>7} {'frames':>6} {'trans':>6}"
    print(head + f" {'mean':>6} {'p95':>6} {'max':>6} {'bridges':>7}")
    for data, methods in results["quality"].items():
        for method, rows in methods.items():
            for r in rows:
                print(
                    f"{data:<12} {method:<12} {r['layer']:<11} {r['threshold']:6.2f} "
                    f"{r['clips']:>3}/{r['members']:<3} {r['frames_share']:6.0%} {r['transitions']:6d} "
                    f"{r['rms_mean']:6.2f} {r['rms_p95']:6.2f} {r['rms_max']:6.2f} {r['bridges']:7d}"
                )
    for r in results.get("rates", []):
        print(
            f"30 vs 120 fps, {r['layer']}: threshold {r['threshold_30']:.2f} / {r['threshold_120']:.2f}, "
            f"same clips: {r['same_clips']}, transitions within a frame: {r['matched_30_in_120']:.0%} of the 30 fps "
            f"ones, {r['matched_120_in_30']:.0%} of the 120 fps ones"
        )
    for r in results.get("search", []):
        print(
            f"threshold search, {r['layer']}: bisection {r['bisection_threshold']:.3f} in "
            f"{r['bisection_seconds'] * 1e3:.1f} ms; sweep {r['sweep_threshold']:.3f} in {r['sweep_seconds']:.2f} s "
            f"({r['sweep_probes']} probes); same: {r['same']}"
        )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=REPO / "data" / "bandai-namco-1", help="a folder of BVH clips")
    parser.add_argument("--no-120", action="store_true", help="skip the 120 fps resample")
    parser.add_argument("--no-reference", action="store_true", help="skip the plain sweep")
    args = parser.parse_args()
    results: dict = {"quality": {}}
    with tempfile.TemporaryDirectory(prefix="mlmg-conn-") as tmp:
        work = Path(tmp)
        folders = {"30 fps": args.data}
        if not args.no_120:
            folders["120 fps"] = resampled_folder(args.data, work, 120.0)
        autos: dict = {}
        for data, folder in folders.items():
            results["quality"][data] = {}
            for method, build in METHODS.items():
                place = work / f"{data} {method}".replace(" ", "_").replace("%", "")
                place.mkdir()
                keep = autos if method == "auto" else None
                results["quality"][data][method] = layer_rows(project_file(folder, place, build), keep)
        if len(autos) == 2:
            results["rates"] = compare_rates(*autos.values())
        if not args.no_reference:
            results["search"] = search_against_reference(project_file(args.data, work, {}))
    print_table(results)
    print(json.dumps(results, indent=1))
    return 0 if all(r["same"] for r in results.get("search", [])) else 1


if __name__ == "__main__":
    sys.exit(main())
