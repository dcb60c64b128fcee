"""Which Host headers a loopback server answers: every loopback form (any 127.x.y.z, ``[::1]``,
``localhost``, with or without a port) and nothing else, which defeats DNS rebinding (a foreign
page whose name was re-pointed at 127.0.0.1 still sends its own name as Host)."""

from __future__ import annotations

import ipaddress
import re

from starlette.responses import PlainTextResponse
from starlette.types import ASGIApp, Receive, Scope, Send

LOOPBACK_NAMES = ("localhost",)
_HOST = re.compile(r"(\[[^\]]*\]|[^:\[\]]*)(?::\d+)?")  # a name or [IPv6 address], then :port or nothing


def is_loopback(host: str) -> bool:
    """An address or name (as given to ``--host``, or in a Host header without its port) that
    only this machine can reach."""
    host = host.strip().lower().removesuffix(".")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    if host in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def host_name(header: str) -> str:
    """The name or address of a Host header, without its port (``[::1]:8000`` -> ``[::1]``); a
    header that is not a name or bracketed address with an optional port comes back whole."""
    header = header.strip()
    parts = _HOST.fullmatch(header)
    return parts.group(1) if parts else header


class LoopbackHostGuard:
    """Refuse (HTTP 400; a websocket before it is accepted) any request whose Host is not loopback."""

    def __init__(self, app: ASGIApp):
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] in ("http", "websocket"):
            headers = dict(scope.get("headers") or [])
            host = headers.get(b"host", b"").decode("latin-1")
            if not is_loopback(host_name(host)):
                if scope["type"] == "websocket":
                    await send({"type": "websocket.close", "code": 1008, "reason": "invalid host header"})
                else:
                    await PlainTextResponse("Invalid host header", status_code=400)(scope, receive, send)
                return
        await self.app(scope, receive, send)
