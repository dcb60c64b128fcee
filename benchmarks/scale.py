"""Scale: a library shaped like real ones, built and used as a user would.

    python benchmarks/scale.py [--sizes 32k,128k,385k] [--dask-sizes SIZES] [--workdir DIR] [--reuse]

Libraries of about 32k, 128k and 385k frames of short takes (0.5-15 s, median about 4 s: at 385k,
2,921 clips) are cut from mirrored, time-warped copies of ../shared/data/bandai-namco-1
(benchmarks/scale_library.py) in a temporary folder (or --workdir, reused across runs). Each is
configured by `mlmg init FOLDER -o project.toml` and built by `mlmg build project.toml` with no
edits (so no fixed thresholds: each layer's is chosen for coverage) and --no-cache, each command
a child process measured for wall seconds and peak RSS (the process tree's resident memory,
sampled every 0.1 s, and the child's own peak). Then `mlmg run G -c "WALK for 5 sec"`, `mlmg
serve G` (seconds to the first pose frame on a websocket), `mlmg info G`, and the file's size
(the first run, unmeasured, compiles the run time's numba kernels into their cache first);
the build's own profile (each phase's seconds and peak memory) is read from the file. For the
sizes in --dask-sizes the build runs again on a 2-worker LocalCluster (--workers 2): both files
must hold the same graph (mlmg.graph.store.content_digest). Prints a table per size, then JSON.
Goals (issue 25) at 385k frames: build <= 600 s and <= 4 GB, file <= 1.2 GB, run <= 8 s and <= 2
GB, first served frame <= 8 s, info <= 5 s.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
import zipfile
from pathlib import Path

from scale_library import DEFAULT_DATA, make_library

MLMG = [sys.executable, "-m", "mlmg"]
SIZES = {"32k": 32_000, "128k": 128_000, "385k": 385_000}
GOALS = {"build_s": 600, "build_rss_gb": 4.0, "file_gb": 1.2, "run_s": 8, "run_rss_gb": 2.0,
         "serve_first_frame_s": 8, "info_s": 5}  # fmt: skip
GOAL_SIZE = "385k"

PROBE = """
import json, sys
from mlmg.graph.store import load_graph
graph = load_graph(sys.argv[1])
frames = sum(c.n_frames for c in graph.clips)
print(json.dumps({"frames": frames, "clips": len(graph.clips), "layers": {
    lg.name: {"threshold": lg.threshold, "transitions": int(lg.graph.transitions.size),
              "per_frame": lg.graph.transitions.size / frames, "clips_kept": int(lg.graph.clips_present().size)}
    for lg in graph.layers}}))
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


def build_profile(graph: Path) -> list[dict]:
    """The phases `mlmg build` kept in the file's manifest."""
    with zipfile.ZipFile(graph) as zf:
        return json.loads(zf.read("manifest.json"))["build_profile"]["phases"]


_warm: list[bool] = []  # whether a run has compiled the run time's kernels yet


def run_size(name: str, frames: int, workdir: Path, dask: bool, reuse: bool) -> dict:
    from mlmg.graph.store import content_digest

    folder = make_library(frames, workdir / f"lib-{name}")
    config, graph = workdir / f"{name}.toml", workdir / f"{name}.mlmg"
    row: dict = {"size": name, "library": json.loads((folder / "library.json").read_text())}
    record = workdir / f"{name}.build.json"
    if not (reuse and graph.is_file() and record.is_file()):
        init = measured([*MLMG, "init", str(folder), "-o", str(config), "--force"])
        build = measured([*MLMG, "build", str(config), "-o", str(graph), "--no-cache", "--force"])
        record.write_text(json.dumps({"init_s": init["seconds"], "build_s": build["seconds"],
                                      "build_rss_gb": build["peak_rss_gb"]}))  # fmt: skip
    row.update(json.loads(record.read_text()), file_gb=graph.stat().st_size / 1e9, profile=build_profile(graph))
    probe = subprocess.run([sys.executable, "-c", PROBE, str(graph)], capture_output=True, text=True, check=True)
    row.update(json.loads(probe.stdout))
    walk = [*MLMG, "run", str(graph), "-c", "WALK for 5 sec", "-o", str(workdir / f"{name}-walk.bvh")]
    if not _warm:  # the first run in a fresh clone compiles (and caches) the run time's numba kernels
        measured(walk)
        _warm.append(True)
    run = measured(walk)
    row.update(run_s=run["seconds"], run_rss_gb=run["peak_rss_gb"])
    info = measured([*MLMG, "info", str(graph)])
    row.update(info_s=info["seconds"], info_rss_gb=info["peak_rss_gb"])
    row["serve_first_frame_s"] = first_frame(graph)["seconds"]
    if dask:
        other = workdir / f"{name}-dask.mlmg"
        cluster = measured([*MLMG, "build", str(config), "-o", str(other), "--no-cache", "--force", "--workers", "2"])
        row.update(dask_build_s=cluster["seconds"], dask_build_rss_gb=cluster["peak_rss_gb"],
                   dask_same_graph=content_digest(graph) == content_digest(other))
    return row


def print_table(rows: list[dict]) -> None:
    """One line per size (goals checked on GOAL_SIZE), then each build's phases."""
    head = ["size", "clips", "frames", "build s", "RSS GB", "file GB", "kept clips", "trans/frame", "run s",
            "run GB", "serve s", "info s", "dask same"]
    lines = [head]
    for r in rows:
        per_frame = sum(v["per_frame"] for v in r["layers"].values())
        kept = "/".join(str(v["clips_kept"]) for v in r["layers"].values())
        lines.append([r["size"], f"{r['clips']}", f"{r['frames']}", f"{r['build_s']:.0f}", f"{r['build_rss_gb']:.2f}",
                      f"{r['file_gb']:.2f}", kept, f"{per_frame:.1f}", f"{r['run_s']:.1f}", f"{r['run_rss_gb']:.2f}",
                      f"{r['serve_first_frame_s']:.1f}", f"{r['info_s']:.1f}", str(r.get("dask_same_graph", "-"))])
    widths = [max(len(line[i]) for line in lines) for i in range(len(head))]
    for line in lines:
        print("  ".join(c.rjust(w) for c, w in zip(line, widths, strict=True)))
    for r in rows:
        if r["size"] == GOAL_SIZE:
            met = {k: r[k] <= v for k, v in GOALS.items()}
            print(f"\ngoals at {GOAL_SIZE}: " + ", ".join(f"{k} {r[k]:.2f} <= {v} {'yes' if ok else 'NO'}"
                                                      for (k, v), ok in zip(GOALS.items(), met.values(), strict=True)))
    for r in rows:
        print(f"\n{r['size']}: the build's phases (seconds summed over the layers, largest peak RSS)")
        totals: dict[str, list[float]] = {}
        for p in r["profile"]:
            t = totals.setdefault(p["phase"], [0.0, 0.0])
            t[0] += p["seconds"]
            t[1] = max(t[1], p["peak_bytes"] / 1e9)
        for phase, (seconds, peak) in totals.items():
            print(f"  {phase:<20} {seconds:8.1f} s  {peak:6.2f} GB")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="32k,128k,385k", help="comma-separated: 32k, 128k, 385k")
    parser.add_argument("--dask-sizes", default="", help="sizes built again on a 2-worker LocalCluster")
    parser.add_argument("--workdir", type=Path, default=None, help="keep libraries and graphs here (reused)")
    parser.add_argument("--reuse", action="store_true", help="keep a graph already built in --workdir (and its "
                        "recorded build time and memory) instead of building it again")
    args = parser.parse_args()
    if not DEFAULT_DATA.is_dir():
        print(f"the Bandai-Namco data set is not at {DEFAULT_DATA}: this benchmark needs it", file=sys.stderr)
        return 2
    sizes = [s for s in args.sizes.split(",") if s]
    unknown = [s for s in sizes if s not in SIZES]
    if unknown:
        print(f"unknown size {unknown[0]!r}: the sizes are {', '.join(SIZES)}", file=sys.stderr)
        return 2
    dask = set(args.dask_sizes.split(",")) if args.dask_sizes else set()
    workdir = args.workdir or Path(tempfile.mkdtemp(prefix="mlmg-scale-"))
    workdir.mkdir(parents=True, exist_ok=True)
    rows = [run_size(s, SIZES[s], workdir, s in dask, args.reuse) for s in sizes]
    print_table(rows)
    report = {"cpus": os.cpu_count(), "load_average": os.getloadavg(), "rows": rows, "goals": GOALS}
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
