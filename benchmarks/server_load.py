"""The viewer under load: 32 well-behaved tabs on a real server (``mlmg serve`` on loopback, in its
own process) while one more client floods it with ``step`` messages of 300 frames and
downloads of its recording, 10 at a time.

Prints JSON and a table: for the 32 tabs, frames per second (the slowest tab and the mean) and
the p99 and largest gap between frames, as the tabs' clock saw them arrive ("client") and as the
server's play loop stamped them ("server": header float 3, the loop time each frame was made
at, which a busy client process cannot blur), without and with the flooding client; with
``--baseline REV`` the same runs on the server of an older commit (from ``git archive``) beside
it, measured by the client only (an old server stamps nothing).

    python benchmarks/server_load.py [--graph bandai.mlmg] [--clients 32] [--seconds 4] [--baseline REV]

``measure`` is also what tests/test_server_load.py runs.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import re
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import numpy as np
from websockets.asyncio.client import connect

REPO = Path(__file__).resolve().parents[1]
NOMINAL_FPS = 30.0
STAMP_WRAP = 1024.0  # the server stamps its loop time modulo this (float32 keeps ~0.1 ms of it)
FLOOD_STEPS = 100  # step messages per burst, each of 300 frames
FLOOD_DOWNLOADS = 10  # downloads in flight at once


@dataclass
class Tab:
    """What one well-behaved tab saw: each frame's arrival (its clock) and server stamp."""

    arrivals: list[float] = field(default_factory=list)
    stamps: list[float] = field(default_factory=list)
    refused: str | None = None


@dataclass
class Flood:
    steps_sent: int = 0
    downloads: dict[int, int] = field(default_factory=dict)  # HTTP status -> count
    bytes_downloaded: int = 0


@contextlib.contextmanager
def running_server(graph: Path, sessions: int, source: Path | None = None) -> Iterator[str]:
    """What ``mlmg serve GRAPH --port 0`` runs, in a child process (from ``source``, a src/ tree,
    if given), with room for ``sessions`` tabs; yields its address once it is up and stops it
    afterwards."""
    env = dict(os.environ)
    if source is not None:
        env["PYTHONPATH"] = str(source)
    child = (
        "import functools, sys; from pathlib import Path; import mlmg.apps.server.commands as c; "
        "c.create_app = functools.partial(c.create_app, max_sessions=int(sys.argv[2])); "
        "c.serve(Path(sys.argv[1]), port=0)"
    )
    command = [sys.executable, "-c", child, str(graph), str(sessions)]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    try:
        assert process.stdout is not None
        line = process.stdout.readline()  # the address, printed once the port is bound
        found = re.search(r"http://\S+/", line)
        if found is None:
            raise RuntimeError(f"the server did not start: {line}{process.stdout.read()}")
        yield found.group(0)
    finally:
        process.terminate()
        try:
            process.wait(10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


async def _watch(url: str, tab: Tab, stop: asyncio.Event) -> None:
    async with connect(url.replace("http", "ws", 1) + "ws", max_size=None) as ws:
        hello = json.loads(await ws.recv())
        if hello["type"] != "hello":
            tab.refused = hello.get("message", hello["type"])
            return
        while not stop.is_set():
            try:
                message = await asyncio.wait_for(ws.recv(), 0.5)
            except TimeoutError:
                continue
            if isinstance(message, bytes):
                tab.arrivals.append(time.perf_counter())
                tab.stamps.append(float(np.frombuffer(message, "<f4", count=4, offset=0)[3]))


async def _flood(url: str, flood: Flood, stop: asyncio.Event) -> None:
    """Step messages of 300 frames in bursts of 100 and downloads 10 at a time, reading all it is sent."""
    async with connect(url.replace("http", "ws", 1) + "ws", max_size=None) as ws, httpx.AsyncClient(
        base_url=url, timeout=60
    ) as http:
        hello = json.loads(await ws.recv())

        async def drain() -> None:
            with contextlib.suppress(Exception):
                async for _ in ws:
                    pass

        async def download() -> None:
            while not stop.is_set():
                try:
                    async with http.stream("GET", hello["download"]) as response:
                        async for chunk in response.aiter_bytes():
                            flood.bytes_downloaded += len(chunk)
                        flood.downloads[response.status_code] = flood.downloads.get(response.status_code, 0) + 1
                except httpx.HTTPError:
                    flood.downloads[0] = flood.downloads.get(0, 0) + 1
                await asyncio.sleep(0.05)

        tasks = [asyncio.create_task(drain()), *(asyncio.create_task(download()) for _ in range(FLOOD_DOWNLOADS))]
        step = json.dumps({"type": "step", "frames": 300})
        with contextlib.suppress(Exception):
            while not stop.is_set():
                for _ in range(FLOOD_STEPS):
                    await ws.send(step)
                    flood.steps_sent += 1
                await asyncio.sleep(0.1)
        stop_tasks = [t for t in tasks if not t.done()]
        for task in stop_tasks:
            task.cancel()
        await asyncio.gather(*stop_tasks, return_exceptions=True)


def _gaps(times: np.ndarray, wrap: float | None = None) -> np.ndarray:
    gaps = np.diff(times)
    return np.mod(gaps, wrap) if wrap is not None else gaps


def summarize(tabs: list[Tab], start: float, end: float) -> dict:
    """fps and frame gaps of the frames that arrived in [start, end), each tab and pooled."""
    fps, gaps, stamp_fps, stamp_gaps = [], [], [], []
    for tab in tabs:
        arrivals = np.array(tab.arrivals)
        inside = (arrivals >= start) & (arrivals < end)
        fps.append(inside.sum() / (end - start))
        gaps.append(_gaps(arrivals[inside]))
        stamps = np.array(tab.stamps)[inside]
        stamp_gaps.append(_gaps(stamps, STAMP_WRAP))
        span = stamp_gaps[-1].sum()
        stamp_fps.append(len(stamp_gaps[-1]) / span if span > 0 else 0.0)
    pooled, stamped = np.concatenate(gaps), np.concatenate(stamp_gaps)
    return {
        "tabs": len(tabs),
        "refused": sum(t.refused is not None for t in tabs),
        "client_fps_min": round(float(min(fps)), 2),
        "client_fps_mean": round(float(np.mean(fps)), 2),
        "client_p99_gap_ms": round(float(np.percentile(pooled, 99)) * 1e3, 1) if pooled.size else None,
        "client_max_gap_ms": round(float(pooled.max()) * 1e3, 1) if pooled.size else None,
        "server_fps_min": round(float(min(stamp_fps)), 2),
        "server_p99_gap_ms": round(float(np.percentile(stamped, 99)) * 1e3, 1) if stamped.size else None,
        "server_max_gap_ms": round(float(stamped.max()) * 1e3, 1) if stamped.size else None,
    }


async def _measure(url: str, clients: int, seconds: float, flood: bool, warmup: float) -> dict:
    stop = asyncio.Event()
    tabs = [Tab() for _ in range(clients)]
    watchers = [asyncio.create_task(_watch(url, tab, stop)) for tab in tabs]
    flooding = Flood()
    flooder = asyncio.create_task(_flood(url, flooding, stop)) if flood else None
    start = time.perf_counter() + warmup
    await asyncio.sleep(warmup + seconds)
    end = time.perf_counter()
    stop.set()
    await asyncio.gather(*watchers, *([flooder] if flooder else []))
    result = summarize(tabs, start, end)
    if flood:
        result["flood"] = {
            "steps_sent": flooding.steps_sent,
            "downloads": flooding.downloads,
            "mb_downloaded": round(flooding.bytes_downloaded / 1e6, 1),
        }
    return result


def measure(url: str, clients: int = 32, seconds: float = 4.0, flood: bool = True, warmup: float = 1.0) -> dict:
    """Drive ``clients`` tabs (and the flooding client) against the server at ``url`` for
    ``warmup`` + ``seconds``; the figures of the last ``seconds``."""
    return asyncio.run(_measure(url, clients, seconds, flood, warmup))


def _old_source(rev: str, into: Path) -> Path:
    """The src/ tree of commit ``rev``."""
    archive = subprocess.run(["git", "-C", str(REPO), "archive", rev, "src"], check=True, capture_output=True).stdout
    archive_path = into / "src.tar"
    archive_path.write_bytes(archive)
    with tarfile.open(archive_path) as tar:
        tar.extractall(into, filter="data")
    return into / "src"


def _table(rows: list[tuple[str, dict]]) -> str:
    head = f"{'server':<10} {'flood':<6} {'fps min':>8} {'fps mean':>9} {'p99 gap':>8} {'max gap':>8}" \
           f" {'srv fps min':>12} {'srv p99':>8} {'srv max':>8}"
    lines = [head, "-" * len(head)]
    for name, r in rows:
        def ms(v: float | None) -> str:
            return "-" if v is None else f"{v:.0f} ms"

        lines.append(
            f"{name.split(':')[0]:<10} {name.split(':')[1]:<6} {r['client_fps_min']:>8.1f} {r['client_fps_mean']:>9.1f}"
            f" {ms(r['client_p99_gap_ms']):>8} {ms(r['client_max_gap_ms']):>8} {r['server_fps_min']:>12.1f}"
            f" {ms(r['server_p99_gap_ms']):>8} {ms(r['server_max_gap_ms']):>8}"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--graph", type=Path, help="a .mlmg file (default: the bundled sample, built now)")
    parser.add_argument("--clients", type=int, default=32)
    parser.add_argument("--seconds", type=float, default=4.0)
    parser.add_argument("--baseline", help="also measure the server of this commit (e.g. the one before the fix)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="mlmg-load-") as tmp:
        graph = args.graph
        if graph is None:
            sys.path.insert(0, str(Path(__file__).parent))
            from sample import sample_graph

            from mlmg.graph.store import save_graph

            graph = Path(tmp) / "bandai.mlmg"
            save_graph(sample_graph(None), graph)
        servers = [("current", None)]
        if args.baseline:
            servers.append((args.baseline[:10], _old_source(args.baseline, Path(tmp))))
        rows = []
        for name, source in servers:
            for flood in (False, True):
                with running_server(graph, args.clients + 1, source) as url:
                    rows.append((f"{name}:{'yes' if flood else 'no'}", measure(url, args.clients, args.seconds, flood)))
    print(json.dumps({"clients": args.clients, "seconds": args.seconds, "runs": dict(rows)}, indent=2))
    print(_table(rows))


if __name__ == "__main__":
    main()
