"""The viewer's web app: the page, its static files, the model description and one websocket per
browser tab, each with its own pose source, all played by one stepping loop (``stepper``).

The only files read are the package's static files and the one graph or BVH path given to
``create_app`` (read once, at creation); no request names a path. Each connection runs in its
own tasks and a failure in one is reported to that tab and ends only that session.

No tab can stall the others: its messages are read at most ``MESSAGES_PER_SECOND`` (beyond
that the server stops reading them, which slows only that client), its step frames are played by
the loop at a bounded rate (``stepper``), a script is checked on a worker thread, a download is
formatted by a worker process and streamed in pieces (``downloads``), one per session and
``DOWNLOAD_SLOTS`` server-wide, and a client that takes more than ``SEND_TIMEOUT`` seconds to
take a message is closed (``launch`` also has uvicorn drop a client that stops answering pings).
"""

from __future__ import annotations

import contextlib
import json
import logging
import re
from collections.abc import AsyncIterator, Awaitable, Callable
from pathlib import Path
from urllib.parse import urlsplit

import anyio
import anyio.to_thread
from fastapi import FastAPI, HTTPException, WebSocket
from fastapi.responses import FileResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from starlette.websockets import WebSocketDisconnect, WebSocketDisconnected

from mlmg.apps.server.downloads import Download, Formatter, Snapshot
from mlmg.apps.server.hosts import LoopbackHostGuard
from mlmg.apps.server.session import (
    CLIP_LAYER,
    EVENT_LIMIT,
    HEADER_FLOATS,
    MAX_SPEED,
    MIN_SPEED,
    RECORD_SECONDS,
    ClipPlayer,
    GraphPlayer,
    Session,
    decode,
)
from mlmg.apps.server.stepper import Clock, LoopClock, Outbox, Stepper
from mlmg.apps.timeline import events_document
from mlmg.graph.multilayer import MultiLayerGraph
from mlmg.graph.store import load_graph
from mlmg.motion.axes import upright
from mlmg.motion.bvh import load_bvh
from mlmg.motion.clip import Clip
from mlmg.motion.skeleton import Skeleton
from mlmg.runtime.controller import Controller, Settings
from mlmg.runtime.crowd import Crowd

STATIC = Path(__file__).parent / "static"
CLOSE_TRY_AGAIN_LATER = 1013
CLOSE_INTERNAL_ERROR = 1011
CLOSE_POLICY = 1008
MESSAGES_PER_SECOND = 50  # a session's messages read a second (and at once, after a quiet second)
SEND_TIMEOUT = 3.0  # seconds a client may take to take one message before it is closed
DOWNLOAD_SLOTS = 2  # downloads streaming at once, server-wide (one per session)

log = logging.getLogger("mlmg.apps.server")
Send = Callable[[list[bytes | dict]], Awaitable[None]]


def create_app(
    graph_path: str | Path | None = None,
    bvh_path: str | Path | None = None,
    max_sessions: int = 32,
    *,
    loopback_only: bool = False,
    clock: Callable[[], Clock] = LoopClock,
    settings: Settings | None = None,
) -> FastAPI:
    """The app for one graph (``mlmg serve``) or one BVH file (``mlmg view``); exactly one is given.

    The file is read here, so a bad path fails before any port is opened. ``loopback_only``
    answers only requests whose Host is a loopback form, which guards a loopback server against
    DNS rebinding (``hosts``).
    ``clock`` makes the clock of the one play loop that steps every session (wall time unless a
    test gives a virtual one); ``settings`` are every tab's controller's.
    """
    if (graph_path is None) == (bvh_path is None):
        raise ValueError("give exactly one of graph_path and bvh_path")
    if max_sessions < 1:
        raise ValueError("max_sessions must be at least 1")
    if graph_path is not None:
        graph = load_graph(graph_path)
        Controller(graph, settings=settings)  # fail now, not in the first tab, if the graph cannot be played
        info = graph_info(graph)
        crowd = Crowd(graph, settings, capacity=max_sessions)  # every tab's controller, stepped together
        stepper = Stepper(graph.fps, clock(), crowd)

        def new_session() -> Session:
            player = GraphPlayer(crowd.add(event_limit=EVENT_LIMIT))
            return Session(
                player, graph.skeleton, graph.fps, run_script=player.run_script, check_script=player.check_script,
                name=graph.name,
            )

        def end_session(session: Session) -> None:
            assert isinstance(session.source, GraphPlayer)
            crowd.remove(session.source.controller)
    else:
        clip = upright(load_bvh(bvh_path))
        info = clip_info(clip)
        stepper = Stepper(clip.fps, clock())

        def new_session() -> Session:
            return Session(ClipPlayer(clip), clip.skeleton, clip.fps, name=clip.name)

        def end_session(session: Session) -> None:
            pass

    info["limits"] = {
        "header_floats": HEADER_FLOATS,
        "min_speed": MIN_SPEED,
        "max_speed": MAX_SPEED,
        "record_seconds": RECORD_SECONDS,
    }
    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        app.state.worker = anyio.CapacityLimiter(1)  # the one thread for checking scripts (made on the loop)
        try:
            async with anyio.create_task_group() as tasks:
                tasks.start_soon(stepper.run)
                yield
                tasks.cancel_scope.cancel()
        finally:
            formatter.close()

    app = FastAPI(title="mlmg viewer", docs_url=None, redoc_url=None, openapi_url=None, lifespan=lifespan)
    if loopback_only:
        app.add_middleware(LoopbackHostGuard)
    app.state.sessions = {}
    sessions: dict[str, Session] = app.state.sessions
    app.state.downloading = set()  # sessions whose recording is being downloaded
    downloading: set[str] = app.state.downloading
    formatter = Formatter()
    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    @app.get("/", include_in_schema=False)
    async def index() -> FileResponse:
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-cache"})

    @app.get("/api/info")
    async def model_info() -> JSONResponse:
        """The skeleton, the layers with their clips and tags: everything the page lays out."""
        return JSONResponse(info)

    @app.get("/api/sessions/{session_id}/played.bvh")
    async def download(session_id: str) -> Download:
        """The poses a live session has streamed (its last minutes), as a BVH file."""
        session = sessions.get(session_id)
        if session is None:
            raise HTTPException(404, "no such session: a recording lives as long as its page is open")
        if session.recorder.count == 0:
            raise HTTPException(409, "nothing has played yet")
        if session_id in downloading:
            raise HTTPException(429, "this session's recording is already being downloaded; wait for that to finish")
        if len(downloading) >= DOWNLOAD_SLOTS:
            raise HTTPException(
                503,
                f"the viewer is busy: {DOWNLOAD_SLOTS} downloads are running, its limit; try again in a moment",
                headers={"Retry-After": "2"},
            )
        snapshot = Snapshot.of(session.recorder, session.skeleton, session.fps)  # here, on the loop it plays on
        downloading.add(session_id)
        filename = re.sub(r"[^A-Za-z0-9_.-]+", "_", session.name)[:60] + "-played.bvh"
        return Download(formatter.pieces(snapshot), filename, done=lambda: downloading.discard(session_id))

    layers = [(layer["name"], layer["parent"]) for layer in info["layers"]]

    @app.get("/api/sessions/{session_id}/events.json")
    async def events_file(session_id: str) -> JSONResponse:
        """A live session's event log (its newest EVENT_LIMIT events) as an events file, which
        `mlmg plot timeline` draws: the timeline the page shows, and further back."""
        session = sessions.get(session_id)
        if session is None:
            raise HTTPException(404, "no such session: an event log lives as long as its page is open")
        source = session.source
        doc = events_document(layers, session.fps, source.time, [e.as_dict() for e in source.events])
        filename = re.sub(r"[^A-Za-z0-9_.-]+", "_", session.name)[:60] + ".events.json"
        return JSONResponse(doc, headers={"Content-Disposition": f'attachment; filename="{filename}"'})

    @app.websocket("/ws")
    async def stream(ws: WebSocket) -> None:
        if not _same_origin(ws):
            await ws.close(code=CLOSE_POLICY)  # another site's page may not drive this viewer
            return
        await ws.accept()
        if len(sessions) >= max_sessions:
            refusal = (
                f"the viewer is busy: {max_sessions} sessions are open, its limit; "
                "close another tab and reload this one"
            )
            await _last_words(
                ws, {"type": "refused", "message": refusal}, code=CLOSE_TRY_AGAIN_LATER, reason="too many sessions"
            )
            return
        session: Session | None = None
        try:
            session = new_session()
            sessions[session.id] = session
            await _run(ws, session, stepper, app.state.worker)
        except* (WebSocketDisconnect, WebSocketDisconnected):
            pass  # the tab went away
        except* _Stalled:
            log.warning("viewer session %s closed: its client took no message for %g s", session.id, SEND_TIMEOUT)
            reason = f"not reading: no message could be sent for {SEND_TIMEOUT:g} s"
            await _last_words(ws, code=CLOSE_POLICY, reason=reason)
        except* Exception as failure:  # one session's failure must not reach the others
            exc = failure.exceptions[0]
            log.error("viewer session %s crashed", session.id if session else "(starting)", exc_info=exc)
            crash = f"this session stopped: {type(exc).__name__}: {exc}; reload for a new one"
            await _last_words(ws, {"type": "crashed", "message": crash}, code=CLOSE_INTERNAL_ERROR)
        finally:
            if session is not None:
                sessions.pop(session.id, None)
                stepper.leave(session)
                end_session(session)

    return app


class _Stalled(Exception):
    """The client took no message for SEND_TIMEOUT seconds: it does not read."""


async def _last_words(ws: WebSocket, *messages: dict, code: int, reason: str = "") -> None:
    """Send ``messages`` and close with ``code``, unless the tab has gone or its connection has
    closed meanwhile (then no one is told), or it does not take them within a second."""
    with contextlib.suppress(WebSocketDisconnect, WebSocketDisconnected), anyio.move_on_after(1.0):
        for message in messages:
            await ws.send_text(json.dumps(message))
        await ws.close(code, reason)


async def _run(ws: WebSocket, session: Session, stepper: Stepper, worker: anyio.CapacityLimiter) -> None:
    """Stream poses and answer messages until the tab goes away; the first failure ends both."""
    lock = anyio.Lock()

    async def send(items: list[bytes | dict]) -> None:
        async with lock:
            for item in items:
                with anyio.move_on_after(SEND_TIMEOUT) as scope:
                    if isinstance(item, bytes):
                        await ws.send_bytes(item)
                    else:
                        await ws.send_text(json.dumps(item))
                if scope.cancelled_caught:
                    raise _Stalled

    hello = {
        "type": "hello",
        "session": session.id,
        "download": f"/api/sessions/{session.id}/played.bvh",
        "events": f"/api/sessions/{session.id}/events.json",
    }
    await send([hello, session.status_message()])
    async with anyio.create_task_group() as tasks:

        async def receive_until_closed() -> None:
            await _receive(ws, session, stepper, worker)
            tasks.cancel_scope.cancel()

        tasks.start_soon(_forward, session, stepper.join(session), send, stepper)
        tasks.start_soon(receive_until_closed)


async def _forward(session: Session, outbox: Outbox, send: Send, stepper: Stepper) -> None:
    """Send what the play loop made and the answers posted for this session, in order; raise
    the error that ended its play."""
    async with outbox:
        async for items in outbox:
            await send(items)
            stepper.wake()  # its outbox has room again
    failure = stepper.failure(session)
    if failure is not None:
        raise failure


async def _receive(ws: WebSocket, session: Session, stepper: Stepper, worker: anyio.CapacityLimiter) -> None:
    """Answer the tab's messages, at most MESSAGES_PER_SECOND (a token bucket: beyond it the next
    is not read until its time); the answers go out after the frames already made (in order)."""
    credit, credit_at = float(MESSAGES_PER_SECOND), anyio.current_time()
    while True:
        now = anyio.current_time()
        credit = min(float(MESSAGES_PER_SECOND), credit + (now - credit_at) * MESSAGES_PER_SECOND)
        credit_at = now
        if credit < 1.0:
            await anyio.sleep((1.0 - credit) / MESSAGES_PER_SECOND)
            continue
        credit -= 1.0
        message = await ws.receive()
        if message["type"] == "websocket.disconnect":
            return
        text = message.get("text")
        if text is None:
            refusal = "binary messages are not accepted; send JSON text"
            await stepper.post(session, [{"type": "error", "re": None, "id": None, "message": refusal}])
            continue
        decoded = decode(text)
        if isinstance(decoded, list):  # refused: the error reply
            await stepper.post(session, decoded)
            continue
        if session.checks(decoded):
            await anyio.to_thread.run_sync(session.check, decoded, limiter=worker)
        await stepper.post(session, session.handle(decoded))  # wakes the loop: it may have been "play"


def _same_origin(ws: WebSocket) -> bool:
    """A browser always sends Origin on a websocket; it must be this server's own page."""
    origin = ws.headers.get("origin")
    if origin is None:
        return True  # not a browser (a script or a test client): nothing to protect against
    return urlsplit(origin).netloc.lower() == ws.headers.get("host", "").lower()


# --- what the page is told about the model -----------------------------------------------------


def _skeleton_info(skeleton: Skeleton) -> dict:
    """``hidden``: the joints the page does not draw, all but the pelvis' subtree: a root that
    stands still while the hips carry the path, and a game rig's helpers hanging beside the
    figure (a bone from the root to each foot, and the camera framing the origin)."""
    return {
        "names": list(skeleton.names),
        "parents": [int(p) for p in skeleton.parents],
        "offsets": skeleton.offsets.tolist(),
        "end_sites": [[list(map(float, s)) for s in sites] for sites in skeleton.end_sites],
        "pelvis": skeleton.pelvis(),
        "hidden": [j for j in range(skeleton.n_joints) if j not in skeleton.figure],
    }


def shown_fps(fps: float) -> float:
    """A rate as a page shows it: to 1e-6, so a file's 0.033333 s frame time reads ``30.00003``,
    not the float ``30.000030000029998`` its reciprocal is."""
    return round(fps, 6)


def graph_info(graph: MultiLayerGraph) -> dict:
    """Skeleton and layers (tree, joints, the clips in each layer's graph with that layer's tags)."""
    layers, names = [], graph.clip_names
    for lg in graph.layers:
        clips = [{"name": names[c], "tags": list(lg.tags[c])} for c in lg.graph.clips_present()]
        layers.append({"name": lg.name, "parent": lg.parent, "joints": list(lg.layer.joints), "clips": clips})
    return {
        "mode": "graph",
        "name": graph.name,
        "fps": shown_fps(graph.fps),
        "skeleton": _skeleton_info(graph.skeleton),
        "layers": layers,
        "script": True,
    }


def clip_info(clip: Clip) -> dict:
    """A BVH file as a one-layer model with one clip."""
    joints = list(range(clip.skeleton.n_joints))
    return {
        "mode": "bvh",
        "name": clip.name,
        "fps": shown_fps(clip.fps),
        "skeleton": _skeleton_info(clip.skeleton),
        "layers": [
            {
                "name": CLIP_LAYER,
                "parent": -1,
                "joints": joints,
                "clips": [{"name": clip.name, "tags": list(clip.tags)}],
            }
        ],
        "frames": clip.n_frames,
        "script": False,
    }
