"""The viewer on a real uvicorn server (in a thread, with the configuration ``mlmg serve`` uses):
clients that never read are dropped within seconds, oversize and deeply nested messages are
refused without a traceback, and downloads are streamed with their limits; and on uvicorn's
protocol over an in-memory transport, a send on a connection closed under the app, forced on
every path that sends, ends its session quietly."""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import json
import logging
import re
import socket
import struct
import threading
import time
import tracemalloc

import anyio
import httpx2 as httpx
import numpy as np
import pytest
import uvicorn
from uvicorn.server import ServerState
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from mlmg.apps.server import app as app_module
from mlmg.apps.server import create_app
from mlmg.apps.server.app import DOWNLOAD_SLOTS
from mlmg.apps.server.launch import PING_INTERVAL, PING_TIMEOUT, WS_MAX_BYTES, _listen, server_config
from mlmg.apps.server.protocols import HEAD_TIMEOUT
from mlmg.motion.bvh import format_bvh
from mlmg.motion.clip import Clip


@contextlib.contextmanager
def serving(app):
    """``app`` served on a free loopback port until the block ends; yields (host, port)."""
    sock = _listen("127.0.0.1", 0)
    server = uvicorn.Server(server_config(app))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not server.started:
        assert time.monotonic() < deadline and thread.is_alive(), "the server did not start"
        time.sleep(0.02)
    try:
        yield sock.getsockname()[:2]
    finally:
        server.should_exit = True
        thread.join(30)


class Records(logging.Handler):
    """Every record of the server's loggers (uvicorn's do not reach the root logger)."""

    def __init__(self) -> None:
        super().__init__(logging.DEBUG)
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)

    @contextlib.contextmanager
    def on(self, *names: str):
        loggers = [logging.getLogger(name) for name in names]
        for logger in loggers:
            logger.addHandler(self)
        try:
            yield self
        finally:
            for logger in loggers:
                logger.removeHandler(self)

    def errors(self) -> list[str]:
        formatter = logging.Formatter()
        return [
            f"{r.name}: {r.getMessage()}" + (f"\n{formatter.formatException(r.exc_info)}" if r.exc_info else "")
            for r in self.records
            if r.levelno >= logging.ERROR or r.exc_info
        ]


def stalled_client(host: str, port: int) -> socket.socket:
    """A websocket client that opens its session and then never reads a byte."""
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.connect((host, port))
    sock.sendall(
        f"GET /ws HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
        "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n".encode()
    )
    return sock


def first_message(url: str) -> dict:
    with connect(url, open_timeout=10) as ws:
        return json.loads(ws.recv(timeout=10))


def wait_for(condition, seconds: float, step: float = 0.05) -> float:
    """Seconds until ``condition()`` held (fails after ``seconds``)."""
    start = time.monotonic()
    while not condition():
        assert time.monotonic() - start < seconds, "timed out"
        time.sleep(step)
    return time.monotonic() - start


@pytest.fixture(scope="module")
def live(sample_graph_path):
    app = create_app(graph_path=sample_graph_path, loopback_only=True)
    with serving(app) as (host, port):
        yield app, host, port


def test_clients_that_never_read_are_dropped_within_seconds(live):
    """32 clients that open a session and never read hold every slot for a moment only: within
    PING_INTERVAL + PING_TIMEOUT (and two seconds of grace) a new tab gets in."""
    app, host, port = live
    url = f"ws://{host}:{port}/ws"
    stalled = [stalled_client(host, port) for _ in range(32)]
    try:
        wait_for(lambda: len(app.state.sessions) == 32, 20)
        started = time.monotonic()
        assert first_message(url)["type"] == "refused"  # the 32 hold every slot
        wait_for(lambda: not app.state.sessions, PING_INTERVAL + PING_TIMEOUT + 2.0)
        dropped = time.monotonic() - started
        assert first_message(url)["type"] == "hello"
        print(f"32 clients that never read dropped after {dropped:.1f} s")
    finally:
        for sock in stalled:
            sock.close()


def test_oversize_and_deep_messages_are_refused_without_a_traceback(live):
    app, host, port = live
    url = f"ws://{host}:{port}/ws"
    with Records().on("uvicorn", "mlmg") as log, connect(url) as good, connect(url, max_size=None) as bad:
        json.loads(good.recv(timeout=10))
        json.loads(bad.recv(timeout=10))
        bad.send("[" * 8000 + "]" * 8000)
        while not isinstance(message := bad.recv(timeout=10), str) or json.loads(message)["type"] != "error":
            pass
        assert "JSON nested too deeply" in json.loads(message)["message"]
        bad.send(json.dumps({"type": "script", "text": "a" * WS_MAX_BYTES}))
        with pytest.raises(ConnectionClosed):
            while True:
                bad.recv(timeout=10)
        assert bad.close_code == 1009  # message too big, closed before it was read
        frames = 0
        while frames < 10:  # the other tab plays on
            frames += isinstance(good.recv(timeout=10), bytes)
    assert log.errors() == []


ESCAPED_QUOTES = '"' + '\\"' * 7999  # an unterminated string of 16,000 bytes: a regex for strings took 2 s on it


def test_a_tab_keeps_its_frame_rate_while_four_clients_send_hostile_frames(live):
    """Four clients send 16 KB frames of escaped quotes as fast as they are answered for three
    seconds; each gets its error replies, over and over, and another tab's frames, as the play
    loop stamped them, keep at least 25 fps with no gap of a second (a quadratic check froze it:
    no frame in 8 s). The server here shares its process and the machine with the clients; the
    load test holds 30 fps with such frames in its flood."""
    app, host, port = live
    url = f"ws://{host}:{port}/ws"
    errors = [0] * 4

    def hostile(i: int) -> None:
        with connect(url, max_size=None) as ws:
            json.loads(ws.recv(timeout=10))
            end = time.monotonic() + 3.0
            while time.monotonic() < end:
                ws.send(ESCAPED_QUOTES)
                while not isinstance(reply := ws.recv(timeout=10), str) or json.loads(reply)["type"] != "error":
                    pass
                assert json.loads(reply)["message"].startswith("not JSON: Unterminated string")
                errors[i] += 1

    with connect(url) as good:
        json.loads(good.recv(timeout=10))
        senders = [threading.Thread(target=hostile, args=(i,)) for i in range(4)]
        for sender in senders:
            sender.start()
        stamps = []
        start = time.monotonic()
        while time.monotonic() - start < 3.0:
            message = good.recv(timeout=10)
            if isinstance(message, bytes):
                stamps.append(float(np.frombuffer(message, "<f4", count=4)[3]))
        for sender in senders:
            sender.join(30)
    gaps = np.diff(stamps)
    print(f"hostile frames answered: {errors}; the other tab: {len(gaps) / gaps.sum():.1f} fps, "
          f"largest gap {gaps.max() * 1e3:.0f} ms")
    assert min(errors) >= 30  # each client was answered, over and over
    assert len(gaps) / gaps.sum() >= 25.0 and gaps.max() < 1.0


def closed_by_server(sock: socket.socket) -> bool:
    """Whether the server has closed ``sock`` (its end of file, or a reset), without waiting."""
    try:
        return sock.recv(1 << 16, socket.MSG_DONTWAIT) == b""
    except BlockingIOError:
        return False
    except ConnectionError:
        return True


def length(response: bytes) -> int:
    """The Content-Length of an HTTP response's head."""
    return int(re.search(rb"content-length: (\d+)", response, re.IGNORECASE).group(1))


def test_requests_that_never_finish_their_head_are_dropped_within_the_deadline(live):
    """200 connections that send half a request's head (one of them a byte every quarter second,
    one nothing at all, one after a whole request it was answered) are all closed within
    HEAD_TIMEOUT (and a second of grace), none before it, while a request sent whole on a
    connection opened with them is answered."""
    app, host, port = live
    opened = time.monotonic()
    half = [socket.create_connection((host, port)) for _ in range(200)]
    head = f"GET /api/info HTTP/1.1\r\nHost: {host}:{port}\r\nAccept: */*\r\n"
    try:
        half[2].sendall(f"{head}\r\n".encode())
        answer = b""
        while b"\r\n\r\n" not in answer or len(answer.partition(b"\r\n\r\n")[2]) < length(answer):
            answer += half[2].recv(1 << 16)
        assert answer.startswith(b"HTTP/1.1 200")
        for sock in half[1:]:
            sock.sendall(head.encode())
        with httpx.Client(base_url=f"http://{host}:{port}", timeout=10) as http:
            assert http.get("/api/info").status_code == 200
        trickle = half[1]
        while not all(map(closed_by_server, half)):
            waited = time.monotonic() - opened
            assert waited < HEAD_TIMEOUT + 1.0, f"{sum(map(closed_by_server, half))} of 200 closed after {waited:.1f} s"
            with contextlib.suppress(OSError):
                trickle.sendall(b"X")  # a byte every quarter second does not move the deadline
            time.sleep(0.25 if waited < HEAD_TIMEOUT - 1.0 else 0.05)
            if waited < HEAD_TIMEOUT - 0.5:
                assert not any(map(closed_by_server, half)), f"closed before the deadline, after {waited:.1f} s"
        print(f"200 half-sent requests dropped after {time.monotonic() - opened:.1f} s")
    finally:
        for sock in half:
            sock.close()


def fill_recording(session, frames: int, seed: int = 0) -> None:
    """As if ``session`` had played ``frames`` frames (random poses), without the wait."""
    rng = np.random.default_rng(seed)
    recorder = session.recorder
    quats = rng.normal(size=(frames, *recorder.rotations.shape[1:]))
    recorder.rotations[:frames] = quats / np.linalg.norm(quats, axis=-1, keepdims=True)
    recorder.translations[:frames] = rng.normal(size=(frames, *recorder.translations.shape[1:]))
    recorder.count = frames


def recording(session) -> Clip:
    """The whole of what ``session`` recorded, as one clip (what its download must hold)."""
    return Clip(session.skeleton, *session.recorder.poses(), session.fps)


def test_downloads_are_streamed_one_per_session_within_a_global_limit(live):
    """Five minutes of recording (9,000 frames, 21 MB of BVH) in flight for two sessions: the
    same session's second download is refused (429), a third session's too (503, try again), and
    once one ends the third goes through; the server's memory for a whole download stays below
    the size of its text, which is never held whole; downloads given up midway log nothing."""
    app, host, port = live
    base = f"http://{host}:{port}"
    with contextlib.ExitStack() as stack:
        log = stack.enter_context(Records().on("uvicorn", "mlmg"))
        sockets = [stack.enter_context(connect(f"ws://{host}:{port}/ws")) for _ in range(3)]
        hellos = [json.loads(ws.recv(timeout=10)) for ws in sockets]
        for ws in sockets:
            ws.send(json.dumps({"type": "pause", "paused": True}))
        sessions = [app.state.sessions[h["session"]] for h in hellos]
        wait_for(lambda: all(s.paused for s in sessions), 10)
        time.sleep(0.2)  # a frame already being made
        for i, session in enumerate(sessions):
            fill_recording(session, 9000 if i < 2 else 500, seed=i)
        with httpx.Client(base_url=base, timeout=60) as http:
            held = [http.stream("GET", h["download"]) for h in hellos[:2]]
            responses = [request.__enter__() for request in held]
            assert [r.status_code for r in responses] == [200] * DOWNLOAD_SLOTS
            readers = [response.iter_bytes(65536) for response in responses]  # kept: closing one ends it
            for reader in readers:
                next(reader)  # begun, then not read on
            again = http.get(hellos[0]["download"])
            assert again.status_code == 429 and "already being downloaded" in again.json()["detail"]
            busy = http.get(hellos[2]["download"])
            assert busy.status_code == 503 and busy.headers["retry-after"] == "2"
            for reader, request in zip(readers, held, strict=True):
                reader.close()
                request.__exit__(None, None, None)
            wait_for(lambda: http.get(hellos[2]["download"]).status_code == 200, 20, 0.25)
            clip = recording(sessions[2])
            assert http.get(hellos[2]["download"]).content == format_bvh(clip).encode()  # the file in pieces

            text = format_bvh(recording(sessions[0])).encode()
            expected, digest = len(text), hashlib.sha256(text).hexdigest()
            del text
            got = hashlib.sha256()
            tracemalloc.start()
            try:
                with http.stream("GET", hellos[0]["download"]) as response:
                    for piece in response.iter_bytes(65536):  # read on, kept by no one
                        got.update(piece)
                _, peak = tracemalloc.get_traced_memory()
            finally:
                tracemalloc.stop()
        assert got.hexdigest() == digest  # the 9,000-frame file, whole
        print(f"a 9,000-frame download ({expected / 1e6:.1f} MB): {peak / 1e6:.1f} MB traced at most")
        assert peak < expected
    assert log.errors() == []


# --- a send after the connection closed ----------------------------------------------------------


class Transport:
    """The asyncio transport under a uvicorn protocol, in memory, whose data is slow to reach the
    client (as on a loaded machine): a close reaches the protocol (connection_lost) only once
    the test says the data is out (:meth:`flushed`), and until then the app may still send."""

    def __init__(self, protocol: asyncio.Protocol) -> None:
        self.protocol = protocol
        self.written = bytearray()
        self.closing = self.lost = False

    def write(self, data: bytes) -> None:
        self.written += data

    def close(self) -> None:
        self.closing = True

    abort = close

    def flushed(self) -> None:
        if self.closing and not self.lost:
            self.lost = True
            self.protocol.connection_lost(None)

    def is_closing(self) -> bool:
        return self.closing

    def pause_reading(self) -> None:
        pass

    def resume_reading(self) -> None:
        pass

    def get_extra_info(self, name: str, default=None):
        return {"sockname": ("127.0.0.1", 8000), "peername": ("127.0.0.1", 50000)}.get(name, default)


HANDSHAKE = (
    b"GET /ws HTTP/1.1\r\nHost: 127.0.0.1:8000\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
    b"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n"
)


def oversize_frame_head() -> bytes:
    """The head of a masked text frame longer than WS_MAX_BYTES: uvicorn closes (1009) on it."""
    return bytes([0x81, 0x80 | 127]) + struct.pack("!Q", 2 * WS_MAX_BYTES) + b"\x00\x00\x00\x00"


class CloseBefore:
    """The app between uvicorn and ``app``: just before the app sends the first message that
    ``when`` matches, uvicorn closes the connection (a frame over its size limit arrives) or, if
    ``lost``, the client goes away; the disconnect message uvicorn queues is held back from the
    app until that send is done. So the app sends on a connection closed under it, every time:
    the interleaving a loaded machine produces now and then."""

    def __init__(self, app, when, lost: bool) -> None:
        self.app, self.when, self.lost = app, when, lost
        self.sent = asyncio.Event()
        self.outcome: str | None = None  # what that send did: "sent", or the exception it raised

    async def __call__(self, scope, receive, send) -> None:
        async def held_receive():
            message = await receive()
            if message["type"] == "websocket.disconnect":
                await self.sent.wait()
            return message

        async def closing_send(message):
            if self.sent.is_set() or not self.when(message):
                return await send(message)
            protocol = send.__self__  # uvicorn's protocol of this connection
            if self.lost:
                protocol.transport.close()
                protocol.transport.flushed()
            else:
                protocol.data_received(oversize_frame_head())
            try:
                await send(message)
                self.outcome = "sent"
            except BaseException as exc:
                self.outcome = type(exc).__name__
                raise
            finally:
                self.sent.set()

        await self.app(scope, held_receive, closing_send)


def text_of(kind: str):
    return lambda message: message.get("text") is not None and json.loads(message["text"])["type"] == kind


def open_tab(config, state: ServerState) -> Transport:
    """A connection through the protocol ``mlmg serve`` uses, its handshake sent."""
    protocol = config.ws_protocol_class(config=config, server_state=state, app_state={})
    transport = Transport(protocol)
    protocol.connection_made(transport)
    protocol.data_received(HANDSHAKE)
    return transport


def explode(*_):
    raise RuntimeError("boom")


@pytest.mark.parametrize("lost", [False, True], ids=["closed", "lost"])
@pytest.mark.parametrize("path", ["frame", "refusal", "stalled", "crashed"])
def test_a_send_on_a_connection_closed_under_the_app_ends_the_session_quietly(sample_graph_path, monkeypatch, path,
                                                                               lost):
    """uvicorn closes a connection itself (on a message over its size limit, bad UTF-8, a ping
    unanswered) and tells the app by a disconnect message; what the app sends before it has read
    that message used to raise RuntimeError ("Unexpected ASGI message 'websocket.send', after
    sending 'websocket.close'"), logged as a crashed session. Here the close comes just before a
    send on each path: the play loop's next frame, the refusal of a tab over the limit, the close
    of a client that stopped reading, and the report of a crashed session; and the client goes
    away just before each. The send is a disconnect (an OSError, as ASGI says) or nothing (a
    close once closed), and nothing is logged but the crash itself."""
    monkeypatch.setattr(app_module, "SEND_TIMEOUT", 0.3)
    app = create_app(graph_path=sample_graph_path, max_sessions=1)
    when = {
        "frame": lambda message: message.get("bytes") is not None,
        "refusal": text_of("refused"),
        "stalled": lambda message: message["type"] == "websocket.close",
        "crashed": text_of("crashed"),
    }[path]
    harness = CloseBefore(app, when, lost)
    config = server_config(harness)
    config.load()

    async def main() -> None:
        state = ServerState()
        async with app.router.lifespan_context(app):
            with anyio.fail_after(30):
                tab = open_tab(config, state)
                while b'"hello"' not in tab.written:
                    await asyncio.sleep(0.01)
                if path == "refusal":
                    open_tab(config, state)  # one more than max_sessions
                if path == "stalled":
                    tab.protocol.pause_writing()  # its client reads no more: every send waits
                if path == "crashed":
                    next(iter(app.state.sessions.values())).source.played = explode
                await harness.sent.wait()
                tab.close()
                tab.flushed()
                while state.tasks:
                    await asyncio.sleep(0.01)
        assert not app.state.sessions

    with Records().on("uvicorn", "mlmg") as log:
        asyncio.run(main())
    assert harness.outcome == ("sent" if path == "stalled" and not lost else "ClientDisconnected")  # sent: a no-op
    expected = [e for e in log.errors() if path == "crashed" and "crashed" in e and "RuntimeError: boom" in e]
    assert log.errors() == expected and len(expected) == (path == "crashed")
