"""The viewer under load, as a harness the load test and the benchmark share: a real server
(what ``mlmg serve`` runs, in its own process, on loopback, at a real-time priority where one may
be given) with room for a number of tabs (:func:`running_server`), well-behaved tabs watching it
and a client flooding it meanwhile (:func:`measure`), and what the tabs saw (:func:`summarize`).

benchmarks/server_load.py prints the figures and compares with an older commit's server;
tests/test_server_load.py holds the server to its bar.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import multiprocessing
import os
import re
import resource
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from multiprocessing.queues import Queue
from multiprocessing.synchronize import Event as EventType
from pathlib import Path

import httpx2 as httpx
import numpy as np
from websockets.asyncio.client import ClientConnection, connect

NOMINAL_FPS = 30.0
STAMP_WRAP = 1024.0  # the server stamps its loop time modulo this (float32 keeps ~0.1 ms of it)
FLOOD_STEPS = 100  # step messages per burst, each of 300 frames
FLOOD_SCRIPTS = 5  # script (or hostile) messages per burst (50 a second, what the server reads of a tab)
FLOOD_SCRIPT = " and ".join(["WALK"] * 800)  # 7 KB, resolved in ~15 ms on the sample graph
FLOOD_HOSTILE = '"' + '\\"' * 7999  # 16 KB of escaped quotes: a regex took 2 s to check it
FLOOD_DOWNLOADS = 10  # downloads in flight at once
FLOOD_SESSIONS = 4  # the flooding client's sessions: one downloading, one for each kind of message
REFUSED_RETRY = 0.5  # seconds before a refused download is asked for again (the server says 2)
FIRST_FRAME_TIMEOUT = 180.0  # an older tree's server compiles its numba kernels for its first frame
FLOODS = ("", "steps", "downloads", "scripts", "hostile", "steps+downloads+scripts+hostile")
ANSWERS = ("reply", "error")  # the types of message that answer one
SERVER_PRIORITY = 20  # the server's real-time priority (SCHED_RR) where it may be given one
TABS_PRIORITY = 10  # the tabs', below it
FALLBACK_NICE = -10  # the priority of both where no real-time one may be given
RT_LIMIT_SECONDS = 2.0  # CPU a real-time thread may use without waiting before it is killed (RLIMIT_RTTIME)


@dataclass
class Tab:
    """What one well-behaved tab saw: each frame's arrival (its clock) and server stamp."""

    arrivals: list[float] = field(default_factory=list)
    stamps: list[float] = field(default_factory=list)
    refused: str | None = None


@dataclass
class Flood:
    """What the flooding client did."""

    sent: dict[str, int] = field(default_factory=lambda: dict.fromkeys(("steps", "scripts", "hostile"), 0))
    downloads: dict[int, int] = field(default_factory=dict)  # HTTP status -> count
    bytes_downloaded: int = 0


@dataclass(frozen=True)
class Server:
    """A server running for a measurement: its address, its process, and the priority it got."""

    url: str
    pid: int
    priority: str


@contextlib.contextmanager
def running_server(graph: Path, sessions: int, source: Path | None = None) -> Iterator[Server]:
    """What ``mlmg serve GRAPH --port 0`` runs, in a child process (from ``source``, a src/ tree,
    if given), with room for ``sessions`` tabs; once it plays, at a real-time priority where this
    process may give one (``prioritize``); yields it and stops it afterwards."""
    env = dict(os.environ)
    if source is not None:
        env["PYTHONPATH"] = str(source)
    child = (
        "import functools, importlib, importlib.util, sys; from pathlib import Path; "
        "name = 'mlmg.apps.server.launch'; "  # a tree from before its rename (a --baseline) has it as commands
        "c = importlib.import_module(name if importlib.util.find_spec(name) else 'mlmg.apps.server.commands'); "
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
        asyncio.run(_warm_up(found.group(0)))  # its kernels compiled and its worker up, at the normal priority
        yield Server(found.group(0), process.pid, prioritize(process.pid, SERVER_PRIORITY))
    finally:
        process.terminate()
        try:
            process.wait(10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def prioritize(pid: int, priority: int) -> str:
    """Give each thread of process ``pid`` the real-time priority ``priority`` where this process
    may (root), else the process the highest nice it may set; what it got. At a real-time
    priority no other job on the machine takes its CPU when it wants it, however busy the
    machine is (normal jobs, niced or not, share it by groups that nice does not cross), so what
    is measured is what it does. The processes it starts go back to the normal policy
    (SCHED_RESET_ON_FORK: the download worker's seconds of formatting are not the server's), and
    so do the threads it starts from now, which is why ``_warm_up`` has the server start its
    threads first (one holding the GIL at the normal priority would hold up the loop behind
    the machine's other jobs). A real-time thread that runs RT_LIMIT_SECONDS without waiting for anything is
    killed: a bug cannot take a core for good."""
    try:
        limit = int(RT_LIMIT_SECONDS * 1e6)
        resource.prlimit(pid, resource.RLIMIT_RTTIME, (limit, limit))
        for tid in os.listdir(f"/proc/{pid}/task"):
            os.sched_setscheduler(int(tid), os.SCHED_RR | os.SCHED_RESET_ON_FORK, os.sched_param(priority))
        return f"real-time {priority}"
    except OSError:
        pass
    try:
        os.setpriority(os.PRIO_PROCESS, pid, FALLBACK_NICE)
        return f"nice {FALLBACK_NICE}"
    except OSError:
        return "normal"


def run_queue_seconds(pid: int) -> float:
    """How long the main thread of process ``pid`` has waited for a CPU while it could run
    (Linux's schedstat; 0 where there is none)."""
    try:
        with open(f"/proc/{pid}/task/{pid}/schedstat") as stats:
            return int(stats.read().split()[1]) / 1e9
    except OSError:
        return 0.0


async def _warm_up(url: str) -> None:
    """Wait for the server's first frame (an older tree's compiles its kernels for it), then
    have it check a script and download what it played: its threads for both and its download
    worker start now, before ``prioritize``, not in the measured seconds."""
    ws_url = url.replace("http", "ws", 1) + "ws"
    async with connect(ws_url, open_timeout=FIRST_FRAME_TIMEOUT, ping_interval=None, max_size=None) as ws:
        hello = json.loads(await ws.recv())
        async with asyncio.timeout(FIRST_FRAME_TIMEOUT):
            while not isinstance(await ws.recv(), bytes):
                pass
            await ws.send(json.dumps({"type": "script", "text": "WALK"}))
            while not isinstance(answer := await ws.recv(), str) or json.loads(answer)["type"] not in ANSWERS:
                pass
            if "download" in hello:  # (an old server may have none)
                async with httpx.AsyncClient(base_url=url, timeout=FIRST_FRAME_TIMEOUT) as http:
                    await http.get(hello["download"])


async def _watch(url: str, tab: Tab, first: asyncio.Event, stop: asyncio.Event) -> None:
    async with connect(url.replace("http", "ws", 1) + "ws", max_size=None) as ws:
        hello = json.loads(await ws.recv())
        if hello["type"] != "hello":
            tab.refused = hello.get("message", hello["type"])
            first.set()
            return
        while not stop.is_set():
            try:
                message = await asyncio.wait_for(ws.recv(), 0.5)
            except TimeoutError:
                continue
            if isinstance(message, bytes):
                tab.arrivals.append(time.perf_counter())
                tab.stamps.append(float(np.frombuffer(message, "<f4", count=4)[3]))
                first.set()


async def _flood(url: str, parts: str, seconds: float) -> Flood:
    """For ``seconds``, each on a session of its own: step messages of 300 frames in bursts of
    100 ("steps" in ``parts``), 7 KB script commands in bursts of 5 ("scripts"), 16 KB frames
    of escaped quotes in bursts of 5 ("hostile"), and downloads 10 at a time ("downloads"; each
    asked for again as soon as it ends, or REFUSED_RETRY after a refusal), reading all it is
    sent."""
    flood, stop = Flood(), asyncio.Event()
    ws_url = url.replace("http", "ws", 1) + "ws"
    async with connect(ws_url, max_size=None) as ws, httpx.AsyncClient(base_url=url, timeout=60) as http:
        hello = json.loads(await ws.recv())

        async def drain(socket: ClientConnection) -> None:
            with contextlib.suppress(Exception):
                async for _ in socket:
                    pass

        async def download() -> None:
            while not stop.is_set():
                try:
                    async with http.stream("GET", hello["download"]) as response:
                        async for chunk in response.aiter_bytes():
                            flood.bytes_downloaded += len(chunk)
                        flood.downloads[response.status_code] = flood.downloads.get(response.status_code, 0) + 1
                        refused = response.status_code != 200
                except httpx.HTTPError:
                    flood.downloads[0] = flood.downloads.get(0, 0) + 1
                    refused = True
                await asyncio.sleep(REFUSED_RETRY if refused else 0.0)

        async def bursts(kind: str, text: str, burst: int) -> None:
            """``burst`` messages ``text`` every 0.1 s, counted in ``flood.sent[kind]``."""
            with contextlib.suppress(Exception):
                async with connect(ws_url, max_size=None) as own:
                    reader = asyncio.create_task(drain(own))
                    while not stop.is_set():
                        for _ in range(burst):
                            await own.send(text)
                            flood.sent[kind] += 1
                        await asyncio.sleep(0.1)
                    reader.cancel()

        messages = {
            "steps": (json.dumps({"type": "step", "frames": 300}), FLOOD_STEPS),
            "scripts": (json.dumps({"type": "script", "text": FLOOD_SCRIPT}), FLOOD_SCRIPTS),
            "hostile": (FLOOD_HOSTILE, FLOOD_SCRIPTS),
        }
        tasks = [asyncio.create_task(drain(ws))]
        tasks += [asyncio.create_task(bursts(kind, *messages[kind])) for kind in messages if kind in parts]
        if "downloads" in parts:
            tasks += [asyncio.create_task(download()) for _ in range(FLOOD_DOWNLOADS)]
        await asyncio.sleep(seconds)
        stop.set()
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
    return flood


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
    if not any(np.any(tab.stamps) for tab in tabs):  # an older server stamps nothing
        stamp_fps, stamped = [None], np.array([])
    return {
        "tabs": len(tabs),
        "refused": sum(t.refused is not None for t in tabs),
        "client_fps_min": round(float(min(fps)), 2),
        "client_fps_mean": round(float(np.mean(fps)), 2),
        "client_p99_gap_ms": round(float(np.percentile(pooled, 99)) * 1e3, 1) if pooled.size else None,
        "client_max_gap_ms": round(float(pooled.max()) * 1e3, 1) if pooled.size else None,
        "server_fps_min": None if stamp_fps == [None] else round(float(min(stamp_fps)), 2),
        "server_p99_gap_ms": round(float(np.percentile(stamped, 99)) * 1e3, 1) if stamped.size else None,
        "server_max_gap_ms": round(float(stamped.max()) * 1e3, 1) if stamped.size else None,
    }


async def _watch_all(url: str, clients: int, seconds: float, warmup: float, ready: EventType) -> dict:
    stop = asyncio.Event()
    tabs = [Tab() for _ in range(clients)]
    firsts = [asyncio.Event() for _ in tabs]
    watchers = [asyncio.create_task(_watch(url, tab, first, stop)) for tab, first in zip(tabs, firsts, strict=True)]
    await asyncio.wait_for(asyncio.gather(*(first.wait() for first in firsts)), 60)
    ready.set()
    start = time.perf_counter() + warmup
    await asyncio.sleep(warmup + seconds)
    end = time.perf_counter()
    stop.set()
    await asyncio.gather(*watchers)
    return summarize(tabs, start, end)


def _watch_process(url: str, clients: int, seconds: float, warmup: float, ready: EventType, results: Queue) -> None:
    prioritize(os.getpid(), TABS_PRIORITY)
    results.put(asyncio.run(_watch_all(url, clients, seconds, warmup, ready)))


def _flood_process(url: str, parts: str, seconds: float, results: Queue) -> None:
    flood = asyncio.run(_flood(url, parts, seconds))
    results.put(
        {
            "sent": flood.sent,
            "downloads": flood.downloads,
            "mb_downloaded": round(flood.bytes_downloaded / 1e6, 1),
        }
    )


def measure(
    server: Server,
    clients: int = 32,
    seconds: float = 4.0,
    flood: str = "steps+downloads",
    warmup: float = 1.0,
) -> dict:
    """Drive ``clients`` tabs against ``server`` (and the flooding client, doing what ``flood``
    names: "steps", "downloads", both, or "" for none); once every tab has its first frame,
    ``warmup`` seconds and then ``seconds`` measured. The tabs and the flooding client are
    processes of their own (so its downloads do not slow their reading); the tabs, the
    instrument, at a real-time priority below the server's where that may be set, the flood at
    the normal one, like any other job. ``server_wait_ms_per_s``: how long the server's loop
    waited for a CPU, per second, meanwhile (what the machine's other jobs cost it)."""
    context = multiprocessing.get_context("spawn")
    ready, tab_results, flood_results = context.Event(), context.Queue(), context.Queue()
    tabs = context.Process(target=_watch_process, args=(server.url, clients, seconds, warmup, ready, tab_results))
    tabs.start()
    flooder = None
    try:
        if not ready.wait(90):
            raise RuntimeError("the tabs had no frames after 90 s")
        waited, started = run_queue_seconds(server.pid), time.perf_counter()
        if flood:
            flooder = context.Process(target=_flood_process, args=(server.url, flood, warmup + seconds + 0.5,
                                                                   flood_results))
            flooder.start()
        result = tab_results.get(timeout=warmup + seconds + 60)
        wait = (run_queue_seconds(server.pid) - waited) / (time.perf_counter() - started)
        result.update(priority=server.priority, server_wait_ms_per_s=round(wait * 1e3, 1))
        if flooder is not None:
            result["flood"] = flood_results.get(timeout=60)
        return result
    finally:
        for process in (tabs, flooder):
            if process is not None:
                process.join(10)
                if process.is_alive():
                    process.kill()
