"""``mlmg serve`` and ``mlmg view``: open the file, bind the port, print the address, serve.

The file is read and the port bound before anything is printed, so a wrong path or a busy port
is one clear error (MlmgError) instead of a server that starts and then fails.
"""

from __future__ import annotations

import socket
import sys
import threading
import time
import webbrowser
from pathlib import Path

import uvicorn
from fastapi import FastAPI

from mlmg.apps.server.app import create_app
from mlmg.apps.server.session import MAX_MESSAGE_BYTES
from mlmg.errors import MlmgError

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8000
WS_MAX_BYTES = 4 * MAX_MESSAGE_BYTES  # larger frames are dropped by uvicorn before they are read
_LOOPBACK_NAMES = ("127.0.0.1", "localhost")


def serve(graph_path: Path, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, open_browser: bool = False) -> None:
    """Serve the interactive viewer for a built graph until Ctrl+C."""
    app = create_app(graph_path=graph_path, allowed_hosts=_allowed_hosts(host))
    _serve(app, host, port, open_browser, f"graph {graph_path}")


def view(bvh_path: Path, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, open_browser: bool = False) -> None:
    """Serve the viewer playing one BVH file in a loop until Ctrl+C."""
    app = create_app(bvh_path=bvh_path, allowed_hosts=_allowed_hosts(host))
    _serve(app, host, port, open_browser, f"BVH file {bvh_path}")


def _allowed_hosts(host: str) -> list[str] | None:
    """On loopback only the loopback names may appear in Host, which defeats DNS rebinding."""
    return list(_LOOPBACK_NAMES) if host in _LOOPBACK_NAMES else None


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
    if host not in _LOOPBACK_NAMES and host != "::1":
        print(
            f"warning: listening on {host}: anyone who can reach this machine can open the viewer",
            file=sys.stderr,
            flush=True,
        )
    config = uvicorn.Config(app, ws_max_size=WS_MAX_BYTES, log_level="warning", access_log=False)
    server = uvicorn.Server(config)
    if open_browser:
        threading.Thread(target=_open_when_up, args=(server, url), daemon=True).start()
    server.run(sockets=[sock])


def _open_when_up(server: uvicorn.Server, url: str, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while not server.started and time.monotonic() < deadline:
        time.sleep(0.05)
    if server.started:
        webbrowser.open(url)
