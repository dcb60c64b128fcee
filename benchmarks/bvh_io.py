"""BVH I/O speed on the whole Bandai-Namco set (174 clips, 31,914 frames) in ../shared.

Prints JSON, then a plain table. Times are medians of ``--runs`` runs after a warm-up, so the
numba compile (measured on its own, in a child process with an empty numba cache) and the first
file reads stay out of them. A plain token-splitting parser (numbers by ``np.array(body.split())``,
rotations by one scipy ``Rotation.from_euler`` per joint) parses the same files in the same run, so
the speed-up is a ratio measured on one machine under one load.

    .venv/bin/python benchmarks/bvh_io.py [--runs 5]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

import mlmg
from mlmg.motion._motion_parse import _scan
from mlmg.motion.bvh import format_bvh
from mlmg.motion.clip import Clip

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "bandai-namco-1" / "data"
GOALS = {"parse_s": (1.0, 0.5), "fk_s": (0.5, 0.2)}  # goal, stretch goal (seconds)

# Run in a child process whose numba cache is empty, so the scanner is really compiled.
_FIRST_CALL = """
import sys, time
t0 = time.perf_counter()
import mlmg
t1 = time.perf_counter()
mlmg.load_bvh(sys.argv[1])
t2 = time.perf_counter()
mlmg.load_bvh(sys.argv[1])
t3 = time.perf_counter()
print(t1 - t0, t2 - t1, t3 - t2)
"""


def median_time(fn: Callable[[], object], runs: int) -> float:
    """Median wall time of ``runs`` calls, after one untimed warm-up call."""
    fn()
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def first_call_times(path: Path) -> dict[str, float]:
    """Import, first load (numba compile) and second load of one clip in a cold child process."""
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        out = subprocess.run([sys.executable, "-c", _FIRST_CALL, str(path)], env=env, check=True,
                             capture_output=True, text=True).stdout
    import_s, first_s, second_s = (float(v) for v in out.split())
    return {"import_s": import_s, "first_load_compile_s": first_s, "second_load_s": second_s}


def reference_parse(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """The channel table and local quaternions the plain way: split tokens, one Rotation per joint."""
    header, motion = data.split(b"MOTION", 1)
    tokens = header.split()
    channels = []
    for i, token in enumerate(tokens):
        if token == b"CHANNELS":
            count = int(tokens[i + 1])
            channels.append([t.decode() for t in tokens[i + 2 : i + 2 + count]])
    _, frames_line, _, body = motion.split(b"\n", 3)
    table = np.array(body.split(), dtype=float).reshape(int(frames_line.split()[-1]), -1)
    quats = np.empty((table.shape[0], len(channels), 4))
    column = 0
    for j, chans in enumerate(channels):
        rot = [column + k for k, c in enumerate(chans) if c.endswith("rotation")]
        order = "".join(c[0] for c in chans if c.endswith("rotation"))
        quats[:, j] = Rotation.from_euler(order, table[:, rot], degrees=True).as_quat()
        column += len(chans)
    return table, quats


def check_reference(clips: list[Clip], reference: list[tuple[np.ndarray, np.ndarray]]) -> float:
    """Largest rotation difference (rad) between mlmg and the reference: both must read the same."""
    worst = 0.0
    for clip, (table, quats) in zip(clips, reference, strict=True):
        np.testing.assert_allclose(clip.channel_values, table, rtol=1e-15, atol=0)
        ours = Rotation.from_quat(clip.rotations.reshape(-1, 4))
        worst = max(worst, float((ours.inv() * Rotation.from_quat(quats.reshape(-1, 4))).magnitude().max()))
    return worst


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5, help="timed runs per measurement (median)")
    args = parser.parse_args()
    paths = sorted(DATA.glob("*.bvh"))
    if not paths:
        sys.exit(f"bvh_io: no BVH files in {DATA}; this benchmark needs the Bandai-Namco set in ../shared")

    start = time.perf_counter()
    mlmg.load_bvh(paths[0])
    first_cached_s = time.perf_counter() - start
    first = first_call_times(paths[0])
    total_bytes = sum(p.stat().st_size for p in paths)
    clips = mlmg.load_bvhs(paths)
    n_frames = sum(c.n_frames for c in clips)

    parse_s = median_time(lambda: mlmg.load_bvhs(paths), args.runs)
    serial_s = median_time(lambda: [mlmg.load_bvh(p) for p in paths], args.runs)
    reference_s = median_time(lambda: [reference_parse(p.read_bytes()) for p in paths], args.runs)
    max_rot_diff = check_reference(clips, [reference_parse(p.read_bytes()) for p in paths])
    fk_s = median_time(lambda: [c.positions() for c in clips], args.runs)
    format_s = median_time(lambda: [format_bvh(c) for c in clips], args.runs)
    with tempfile.TemporaryDirectory() as out:
        save_s = median_time(lambda: [mlmg.save_bvh(c, Path(out, f"{c.name}.bvh")) for c in clips], args.runs)

    result = {
        "clips": len(paths),
        "frames": n_frames,
        "megabytes": total_bytes / 1e6,
        "runs": args.runs,
        "threads": os.cpu_count(),
        **first,
        "first_load_this_process_s": first_cached_s,
        "scanner_cache": "hit" if _scan.stats.cache_hits else "compiled",
        "parse_s": parse_s,
        "parse_mb_per_s": total_bytes / 1e6 / parse_s,
        "parse_serial_s": serial_s,
        "reference_parse_s": reference_s,
        "speedup_vs_reference": reference_s / parse_s,
        "reference_max_rotation_diff_rad": max_rot_diff,
        "fk_s": fk_s,
        "fk_frames_per_s": n_frames / fk_s,
        "format_s": format_s,
        "save_s": save_s,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }
    print(json.dumps(result, indent=2))

    def goal(key: str) -> str:
        target, stretch = GOALS[key]
        value = result[key]
        return "stretch met" if value < stretch else "met" if value < target else f"MISSED (< {target} s)"

    rows = [
        ("data", f"{len(paths)} clips, {n_frames} frames, {total_bytes / 1e6:.1f} MB"),
        ("import mlmg", f"{first['import_s']:.3f} s"),
        ("first load, numba compile", f"{first['first_load_compile_s']:.3f} s (cold cache, own process)"),
        ("second load (same clip)", f"{first['second_load_s'] * 1e3:.1f} ms"),
        ("first load, this process", f"{first_cached_s:.3f} s (numba cache {result['scanner_cache']})"),
        ("parse all, load_bvhs", f"{parse_s:.3f} s, {result['parse_mb_per_s']:.0f} MB/s  [goal 1 s, "
                                 f"stretch 0.5 s: {goal('parse_s')}]"),
        ("parse all, one thread", f"{serial_s:.3f} s"),
        ("reference parser", f"{reference_s:.3f} s  (mlmg is {result['speedup_vs_reference']:.1f}x faster; "
                             f"rotations agree to {max_rot_diff:.1e} rad)"),
        ("FK all frames", f"{fk_s:.3f} s, {result['fk_frames_per_s']:,.0f} frames/s  [goal 0.5 s, "
                          f"stretch 0.2 s: {goal('fk_s')}]"),
        ("write all, format_bvh", f"{format_s:.3f} s"),
        ("write all, save_bvh", f"{save_s:.3f} s (atomic, fsync)"),
        ("peak RSS", f"{result['peak_rss_mb']:.0f} MB"),
    ]
    width = max(len(name) for name, _ in rows)
    print()
    for name, value in rows:
        print(f"{name:<{width}}  {value}")


if __name__ == "__main__":
    main()
