"""``mlmg serve`` and ``mlmg view``: open the file, bind the port, print the address, serve.

The file is read and the port bound before anything is printed, so a wrong path or a busy port
is one clear error (MlmgError) instead of a server that starts and then fails.
"""

from __future__ import annotations

import gc
import socket
import sys
import threading
import time
import webbrowser
from pathlib import Path

import uvicorn
from fastapi import FastAPI

from mlmg.apps.server.app import create_app
from mlmg.apps.server.hosts import is_loopback
from mlmg.apps.server.protocols import HeadDeadline, ViewerWebSocket
from mlmg.apps.server.session import MAX_MESSAGE_BYTES
from mlmg.errors import MlmgError
from mlmg.runtime.controller import Settings

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8000
WS_MAX_BYTES = 4 * MAX_MESSAGE_BYTES  # larger messages close the connection (1009) before they are read
PING_INTERVAL = 2.0  # seconds between websocket pings to each client
PING_TIMEOUT = 3.0  # a client that has not answered a ping by then is cut off: it does not read
# How long a thread holds the GIL while another waits for it (Python's default is 5 ms). The play
# loop gives it up at each socket write and waits that long to get it back while a script is
# checked on the worker thread: with 5 ms a client sending long scripts made the other tabs'
# frames 77 ms late (p99), with 0.5 ms 48 ms (python benchmarks/server_load.py).
GIL_SWITCH_SECONDS = 0.0005


def serve(
    graph_path: Path,
    host: str = DEFAULT_HOST,
    port: int = DEFAULT_PORT,
    open_browser: bool = False,
    settings: Settings | None = None,
) -> None:
    """Serve the interactive viewer for a built graph until Ctrl+C; every tab's controller plays
    with ``settings``."""
    app = create_app(graph_path=graph_path, loopback_only=is_loopback(host), settings=settings)
    _serve(app, host, port, open_browser, f"graph {graph_path}")


def view(bvh_path: Path, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, open_browser: bool = False) -> None:
    """Serve the viewer playing one BVH file in a loop until Ctrl+C."""
    app = create_app(bvh_path=bvh_path, loopback_only=is_loopback(host))
    _serve(app, host, port, open_browser, f"clip file {bvh_path}")


def _listen(host: str, port: int) -> socket.socket:
    try:
        family = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0][0]
        return socket.create_server((host, port), family=family)
    except OSError as exc:
        raise MlmgError(
            f"cannot listen on {host}:{port}: {exc.strerror or exc}; is another server using that port? "
            "pick another with --port"
        ) from None


def _serve(app: FastAPI, host: str, port: int, open_browser: bool, what: str) -> None:
    sock = _listen(host, port)
    shown = f"[{host}]" if ":" in host else host
    url = f"http://{shown}:{sock.getsockname()[1]}/"
    print(f"mlmg viewer for {what}: {url}  (Ctrl+C to stop)", flush=True)
    if not is_loopback(host):
        print(
            f"warning: listening on {host}: anyone who can reach this machine can open the viewer",
            file=sys.stderr,
            flush=True,
        )
    server = uvicorn.Server(server_config(app))
    sys.setswitchinterval(GIL_SWITCH_SECONDS)
    gc.freeze()  # the graph's objects live as long as the server: a full collection (~0.1 s) skips them
    if open_browser:
        threading.Thread(target=_open_when_up, args=(server, url), daemon=True).start()
    server.run(sockets=[sock])


def server_config(app: FastAPI) -> uvicorn.Config:
    """How the viewer is served: capped websocket messages, a client that stops reading (so
    stops answering pings) cut off within PING_INTERVAL + PING_TIMEOUT seconds, and one that
    does not finish a request's head within HEAD_TIMEOUT (``protocols``)."""
    return uvicorn.Config(
        app,
        http=HeadDeadline,
        ws=ViewerWebSocket,
        ws_max_size=WS_MAX_BYTES,
        ws_ping_interval=PING_INTERVAL,
        ws_ping_timeout=PING_TIMEOUT,
        log_level="warning",
        access_log=False,
    )


def _open_when_up(server: uvicorn.Server, url: str, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while not server.started and time.monotonic() < deadline:
        time.sleep(0.05)
    if server.started:
        webbrowser.open(url)
