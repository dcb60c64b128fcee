"""Scale: the four-layer build, its memory and file, loading and planning on large libraries.

    python benchmarks/scale.py [--sizes 32k,128k,400k] [--dask-sizes 32k] [--workdir DIR] [--reuse]

Libraries of about 32k, 128k and 400k frames are made from ../shared/data/bandai-namco-1
(mirrored left/right and time-warped copies, so frames differ: benchmarks/scale_library.py) in a
temporary folder (or --workdir, reused across runs). Each is built with the four layers of
examples/bandai.toml by `mlmg build --no-cache` in a child process, measuring wall seconds and
peak RSS (the process tree's resident memory, sampled every 0.1 s, and the child's own peak);
then, each in a fresh process: the graph's load time, the first controller's creation time
(ctl s), transitions kept per frame, the planning time of 200 requests (p50, p99),
`mlmg run G -c "WALK for 5 sec"` (seconds, peak RSS)
and `mlmg serve G` (seconds from start to the first pose frame on a websocket). For the sizes in
--dask-sizes the build runs again on a 2-worker LocalCluster (--workers 2); both files must have
the same SHA-256. The build time is fitted as a + b x (window pairs over the four layers); b
per core projects a 5 M-frame library on a 64-core cluster (an estimate: it assumes this
machine's per-core speed and perfect scaling). The reference: the direct per-pair distance of
benchmarks/build_layers.py, timed in the same run. Prints a table, then JSON.
Goals (issue 15): 400k frames under 20 min, peak RSS under 6 GB, file under 1.5 GB; 128k under
3 min; run under 20 s and 3 GB; first served frame within 10 s.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from scale_library import DEFAULT_DATA, make_library

REPO = Path(__file__).resolve().parents[1]
MLMG = [sys.executable, "-m", "mlmg"]
SIZES = {"32k": 32_000, "128k": 128_000, "400k": 400_000}
GOALS = {"build_400k_s": 1200, "rss_400k_gb": 6.0, "file_400k_gb": 1.5, "build_128k_s": 180, "run_s": 20,
         "run_rss_gb": 3.0, "serve_s": 10}

PROBE = """
import json, sys, time
t0 = time.perf_counter()
from mlmg.graph.store import load_graph
graph = load_graph(sys.argv[1])
load_s = time.perf_counter() - t0
import numpy as np
from mlmg.runtime import search
from mlmg.runtime.controller import Controller
frames = sum(c.n_frames for c in graph.clips)
windows = sum(c.n_frames - graph.window + 1 for c in graph.clips)
layers = {lg.name: {"transitions": int(lg.graph.transitions.size), "per_frame": lg.graph.transitions.size / frames,
                    "clips": int(lg.graph.clips_present().size)} for lg in graph.layers}
t0 = time.perf_counter()
controller = Controller(graph, seed=0)
init_s = time.perf_counter() - t0
times = []
plan = search.LayerSearch.plan
def timed(self, *args, **kwargs):
    t = time.perf_counter()
    out = plan(self, *args, **kwargs)
    times.append(time.perf_counter() - t)
    return out
search.LayerSearch.plan = timed
rng = np.random.default_rng(0)
present = graph.layers[graph.root_layer].graph.clips_present()
for _ in range(200):
    controller.request(graph.root_layer, [int(rng.choice(present))])
    for _ in range(10):
        controller.step()
ms = np.array(times[1:]) * 1000  # the first search loads the compiled kernel
pairs = len(graph.layers) * windows * (windows + 1) / 2
print(json.dumps({"frames": frames, "pairs": pairs, "load_s": load_s, "controller_s": init_s, "layers": layers,
                  "plans": int(ms.size), "plan_p50_ms": float(np.percentile(ms, 50)),
                  "plan_p99_ms": float(np.percentile(ms, 99))}))
"""


def measured(cmd: list[str], cwd: Path | None = None, until=None) -> dict:  # noqa: ANN001
    """Run ``cmd``; wall seconds and peak RSS (max of the sampled process-tree sum and the
    child's own peak). ``until(proc)`` (optional) ends the run early when it returns True."""
    import psutil

    start = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    peak = [0]
    stop = threading.Event()

    def sample() -> None:
        parent = psutil.Process(proc.pid)
        while not stop.is_set():
            try:
                tree = [parent, *parent.children(recursive=True)]
                peak[0] = max(peak[0], sum(p.memory_info().rss for p in tree))
            except psutil.Error:
                pass
            stop.wait(0.1)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    result = until(proc) if until else None
    if until:
        proc.terminate()
    out = proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)
    stop.set()
    sampler.join()
    seconds = time.perf_counter() - start
    if not until and os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{out[-3000:]}")
    return {"seconds": result if until else seconds, "peak_rss_gb": max(peak[0], usage.ru_maxrss * 1024) / 1e9,
            "output": out}


def first_frame(graph: Path) -> dict:
    """Seconds from `mlmg serve` starting to the first pose frame a websocket receives."""
    from websockets.sync.client import connect

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]

    def wait(proc: subprocess.Popen) -> float:
        start = time.perf_counter()
        while time.perf_counter() - start < 120:
            try:
                with connect(f"ws://127.0.0.1:{port}/ws", origin=f"http://127.0.0.1:{port}", open_timeout=2) as ws:
                    while True:
                        if isinstance(ws.recv(timeout=60), bytes):
                            return time.perf_counter() - start
            except (OSError, TimeoutError):
                if proc.poll() is not None:
                    raise RuntimeError("mlmg serve stopped") from None
                time.sleep(0.05)
        raise RuntimeError("no frame within 120 s")

    return measured([*MLMG, "serve", str(graph), "--port", str(port)], until=wait)


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while chunk := fh.read(1 << 24):
            h.update(chunk)
    return h.hexdigest()


def run_size(name: str, frames: int, workdir: Path, dask: bool, reuse: bool) -> dict:
    config = make_library(frames, workdir / f"lib-{name}")
    graph = workdir / f"{name}.mlmg"
    row: dict = {"size": name}
    record = workdir / f"{name}.build.json"
    if not (reuse and graph.is_file() and record.is_file()):
        build = measured([*MLMG, "build", str(config), "-o", str(graph), "--no-cache"])
        record.write_text(json.dumps({"build_s": build["seconds"], "build_rss_gb": build["peak_rss_gb"]}))
    row.update(json.loads(record.read_text()), file_gb=graph.stat().st_size / 1e9)
    probe = subprocess.run([sys.executable, "-c", PROBE, str(graph)], capture_output=True, text=True, check=True)
    row.update(json.loads(probe.stdout))
    run = measured([*MLMG, "run", str(graph), "-c", "WALK for 5 sec", "-o", str(workdir / f"{name}-walk.bvh")])
    row.update(run_s=run["seconds"], run_rss_gb=run["peak_rss_gb"])
    row["serve_first_frame_s"] = first_frame(graph)["seconds"]
    if dask:
        other = workdir / f"{name}-dask.mlmg"
        cluster = measured([*MLMG, "build", str(config), "-o", str(other), "--no-cache", "--workers", "2"])
        row.update(dask_build_s=cluster["seconds"], dask_build_rss_gb=cluster["peak_rss_gb"],
                   dask_same_file=sha256(graph) == sha256(other))
    return row


def reference_pairs_per_s(samples: int = 2000) -> float:
    """The direct per-pair distance (full body, uniform weights) on random window pairs."""
    import numpy as np

    import mlmg
    from mlmg.construct.distance import reference_window_distance

    files = sorted(DEFAULT_DATA.glob("*.bvh"))[:12]
    points = [mlmg.load_bvh(f).positions() for f in files]
    rng = np.random.default_rng(0)
    picks = [(points[a], points[b], int(rng.integers(len(points[a]) - 10)), int(rng.integers(len(points[b]) - 10)))
             for a, b in rng.integers(len(points), size=(samples, 2))]
    w = np.ones(points[0].shape[1])
    t0 = time.perf_counter()
    for pa, pb, i, j in picks:
        reference_window_distance(pa, pb, i, j, w, 10)
    return samples / (time.perf_counter() - t0)


def fit(rows: list[dict]) -> dict:
    """build_s = a + b x pairs (least squares); b per core projects 5 M frames on 64 cores."""
    import numpy as np

    pairs = np.array([r["pairs"] for r in rows])
    seconds = np.array([r["build_s"] for r in rows])
    if len(rows) >= 2:
        b, a = np.polyfit(pairs, seconds, 1)
    else:
        a, b = 0.0, float(seconds[0] / pairs[0])
    per_core_ns = b * (os.cpu_count() or 1) * 1e9
    big = 4 * 5_000_000 * (5_000_000 + 1) / 2
    return {"a_s": float(a), "b_ns_per_pair": float(b * 1e9), "per_core_ns_per_pair": float(per_core_ns),
            "projection_5M_frames_64_cores_h": float(big * per_core_ns * 1e-9 / 64 / 3600),
            "projection_note": "estimate: this machine's per-core speed, perfect scaling over 64 cores, four "
                               "layers of the sample's joints, the clips-x-clips tables not included"}


def print_table(rows: list[dict], reference: float, fitted: dict) -> None:
    head = ["size", "frames", "build s", "RSS GB", "file GB", "trans/frame", "load s", "ctl s", "plan p50", "p99 ms",
            "run s", "run GB", "serve s", "dask s", "same"]
    lines = [head]
    for r in rows:
        per_frame = sum(v["per_frame"] for v in r["layers"].values())
        lines.append([r["size"], f"{r['frames']}", f"{r['build_s']:.0f}", f"{r['build_rss_gb']:.2f}",
                      f"{r['file_gb']:.2f}", f"{per_frame:.1f}", f"{r['load_s']:.2f}", f"{r['controller_s']:.2f}",
                      f"{r['plan_p50_ms']:.2f}",
                      f"{r['plan_p99_ms']:.2f}", f"{r['run_s']:.1f}", f"{r['run_rss_gb']:.2f}",
                      f"{r['serve_first_frame_s']:.1f}", f"{r.get('dask_build_s', float('nan')):.0f}",
                      str(r.get("dask_same_file", "-"))])
    widths = [max(len(line[i]) for line in lines) for i in range(len(head))]
    for line in lines:
        print("  ".join(c.rjust(w) for c, w in zip(line, widths, strict=True)))
    print(f"\nfit: build = {fitted['a_s']:.1f} s + {fitted['b_ns_per_pair']:.3f} ns x window pairs "
          f"({fitted['per_core_ns_per_pair']:.2f} ns per pair and core; the per-pair reference: "
          f"{1e9 / reference:.0f} ns)")
    print(f"projection, 5 M frames on 64 cores: {fitted['projection_5M_frames_64_cores_h']:.1f} h "
          f"({fitted['projection_note']})\n")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="32k,128k,400k", help="comma-separated: 32k, 128k, 400k")
    parser.add_argument("--dask-sizes", default="32k", help="sizes built again on a 2-worker LocalCluster")
    parser.add_argument("--workdir", type=Path, default=None, help="keep libraries and graphs here (reused)")
    parser.add_argument("--reuse", action="store_true", help="keep a graph already built in --workdir (and its "
                        "recorded build time and memory) instead of building it again")
    args = parser.parse_args()
    if not DEFAULT_DATA.is_dir():
        print(f"the Bandai-Namco data set is not at {DEFAULT_DATA}: this benchmark needs it", file=sys.stderr)
        return 2
    sizes = [s for s in args.sizes.split(",") if s]
    dask = set(args.dask_sizes.split(",")) if args.dask_sizes else set()
    workdir = args.workdir or Path(tempfile.mkdtemp(prefix="mlmg-scale-"))
    workdir.mkdir(parents=True, exist_ok=True)
    rows = [run_size(s, SIZES[s], workdir, s in dask, args.reuse) for s in sizes]
    reference = reference_pairs_per_s()
    fitted = fit(rows)
    print_table(rows, reference, fitted)
    report = {"cpus": os.cpu_count(), "load_average": os.getloadavg(), "rows": rows, "fit": fitted,
              "reference_pairs_per_s": reference, "goals": GOALS}
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
