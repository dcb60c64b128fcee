"""The viewer's web API without a browser: info, the pose stream, messages, limits and safety."""

from __future__ import annotations

import json
import logging
import socket
import time

import anyio
import numpy as np
import pytest
from conftest import SAMPLES
from fastapi.testclient import TestClient
from fuzzing import budget
from hypothesis import given
from hypothesis import strategies as st
from starlette.websockets import WebSocketDisconnect

from mlmg.apps.server import app as app_module
from mlmg.apps.server import create_app
from mlmg.apps.server.hosts import is_loopback
from mlmg.apps.server.launch import _listen
from mlmg.apps.server.session import (
    HEADER_FLOATS,
    MAX_JSON_DEPTH,
    MAX_MESSAGE_BYTES,
    ClipPlayer,
    GraphPlayer,
    Recorder,
    Session,
    decode,
    json_depth,
)
from mlmg.apps.server.stepper import LAG_RESET_SECONDS, LoopClock, Stepper
from mlmg.errors import MlmgError, ScriptError
from mlmg.motion.bvh import load_bvh, parse_bvh
from mlmg.runtime.controller import Controller, Settings
from mlmg.runtime.crowd import Crowd
from mlmg.script.resolver import Resolver

WALK_BVH = SAMPLES / "dataset-1_walk_normal_001.bvh"


class VirtualClock:
    """A session clock whose time is what the play loop slept: a frame's 1/30 s passes in a real
    millisecond, and every sleep asked for is kept, so the pacing can be checked exactly."""

    REAL_SECONDS_PER_SLEEP = 0.001  # frames at up to ~1000/s: a test that stops reading is not flooded

    def __init__(self) -> None:
        self.time = 0.0
        self.sleeps: list[float] = []

    def now(self) -> float:
        return self.time

    async def sleep(self, seconds: float) -> None:
        self.sleeps.append(seconds)
        self.time += seconds
        await anyio.sleep(self.REAL_SECONDS_PER_SLEEP)

    def jump(self, seconds: float) -> None:
        """Time passes without the loop: as if the machine had stalled."""
        self.time += seconds


class Clocks(list):
    """The clock factory given to create_app, keeping each session's clock."""

    def __call__(self) -> VirtualClock:
        self.append(VirtualClock())
        return self[-1]


@pytest.fixture(scope="module")
def graph_app(sample_graph_path):
    return create_app(graph_path=sample_graph_path, max_sessions=3, clock=Clocks())


@pytest.fixture()
def client(graph_app):
    with TestClient(graph_app) as c:
        yield c


def next_text(ws, want=None, limit: int = 600) -> dict:
    """The next JSON message (of type ``want``), skipping pose frames and other messages."""
    for _ in range(limit):
        message = ws.receive()
        if message["type"] == "websocket.close":
            raise WebSocketDisconnect(message.get("code", 1000), message.get("reason"))
        if message.get("text") is None:
            continue
        data = json.loads(message["text"])
        if want is None or data["type"] == want:
            return data
    raise AssertionError(f"no {want or 'text'} message in {limit} messages")


def next_frame(ws, limit: int = 600) -> np.ndarray:
    for _ in range(limit):
        message = ws.receive()
        if message.get("bytes") is not None:
            return np.frombuffer(message["bytes"], dtype="<f4")
    raise AssertionError("no pose frame")


def hello(ws) -> dict:
    data = next_text(ws)
    assert data["type"] == "hello"
    return data


def root_and_other_clip(info: dict) -> tuple[str, list[str]]:
    root = next(layer for layer in info["layers"] if layer["parent"] < 0)
    return root["name"], [c["name"] for c in root["clips"]]


# --- the page and the model ----------------------------------------------------------------------


def test_page_and_vendored_three_are_served(client):
    page = client.get("/")
    assert page.status_code == 200 and "importmap" in page.text
    for path in ("viewer.js", "style.css", "vendor/three/three.module.js", "vendor/three/three.core.js",
                 "vendor/three/addons/controls/OrbitControls.js", "vendor/three/LICENSE"):
        response = client.get(f"/static/{path}")
        assert response.status_code == 200, path
    assert "MIT License" in client.get("/static/vendor/three/LICENSE").text


def test_info_lists_every_layer_with_its_clips_and_tags(client, sample_graph):
    info = client.get("/api/info").json()
    assert info["mode"] == "graph" and info["script"] is True
    assert repr(info["fps"]) == repr(round(info["fps"], 6)) and abs(info["fps"] - sample_graph.fps) < 1e-6
    assert info["skeleton"]["names"] == list(sample_graph.skeleton.names)
    assert [layer["name"] for layer in info["layers"]] == [lg.name for lg in sample_graph.layers]
    for layer, lg in zip(info["layers"], sample_graph.layers, strict=True):
        present = [sample_graph.clip_names[c] for c in lg.graph.clips_present()]
        assert [c["name"] for c in layer["clips"]] == present
        assert layer["joints"] == list(lg.layer.joints)
        assert all(c["tags"] == list(lg.tags[sample_graph.clip_index(c["name"])]) for c in layer["clips"])


# --- the stream ----------------------------------------------------------------------------------


def test_stream_sends_float32_poses_and_status(client, sample_graph):
    n_joints = sample_graph.skeleton.n_joints
    with client.websocket_connect("/ws") as ws:
        assert hello(ws)["session"]
        first = next_frame(ws)
        assert first.size == HEADER_FLOATS + n_joints * 7
        quats = first[HEADER_FLOATS : HEADER_FLOATS + 4 * n_joints].reshape(n_joints, 4)
        assert np.allclose(np.linalg.norm(quats, axis=1), 1.0, atol=1e-4)
        status = next_text(ws, "status")
        assert set(status["layers"]) == {lg.name for lg in sample_graph.layers}
        second = next_frame(ws)
        assert second[0] > first[0] and second[1] > first[1]  # frame count and motion time advance


def test_request_changes_the_layer_status(client):
    """Paused, the request shows as pending at once; playing on, the layer arrives at the clip."""
    info = client.get("/api/info").json()
    root, clips = root_and_other_clip(info)
    with client.websocket_connect("/ws") as ws:
        hello(ws)
        ws.send_json({"type": "pause", "paused": True})
        next_text(ws, "reply")
        current = next_text(ws, "status")["layers"][root]["clip"]
        target = next(c for c in clips if c != current)
        ws.send_json({"type": "request", "layer": root, "clips": [target], "id": 7})
        reply = next_text(ws, "reply")
        assert reply == {"type": "reply", "re": "request", "id": 7, "ok": True,
                         "message": f"{root}: {target} requested", "layer": root}
        status = next_text(ws, "status")["layers"][root]
        assert status["pending"] == [target] and status["clip"] == current
        ws.send_json({"type": "pause", "paused": False})
        for _ in range(200):  # 20 s of motion at most
            status = next_text(ws, "status")["layers"][root]
            if status["clip"] == target:
                break
        else:
            raise AssertionError(f"{root} never reached {target}: {status}")
        assert status["mode"] == "play"


def test_frames_are_paced_at_fps_times_speed(sample_graph_path):
    """The play loop sleeps 1 / (fps x speed) per frame, and a session that falls behind drops the
    backlog (one catch-up frame) instead of bursting."""
    clocks = Clocks()
    app = create_app(graph_path=sample_graph_path, clock=clocks)
    with TestClient(app) as client, client.websocket_connect("/ws") as ws:
        hello(ws)
        fps = client.get("/api/info").json()["fps"]
        for _ in range(5):
            next_frame(ws)
        clock = clocks[0]
        before = len(clock.sleeps)
        ws.send_json({"type": "speed", "value": 2.5})
        next_text(ws, "reply")
        after = len(clock.sleeps)
        clock.jump(4 * LAG_RESET_SECONDS)  # a stall: a whole second with a 0.25 s limit
        while len(clock.sleeps) < after + 20:
            next_frame(ws)
    assert before >= 4 and clock.sleeps[:before] == pytest.approx([1 / fps] * before)
    later = clock.sleeps[after:]
    assert later.count(0.0) == 1  # far behind: one frame now, then on the new schedule
    assert [s for s in later if s] == pytest.approx([1 / (fps * 2.5)] * (len(later) - 1))


def test_refused_request_says_why(client, sample_graph):
    with client.websocket_connect("/ws") as ws:
        hello(ws)
        ws.send_json({"type": "request", "layer": sample_graph.layers[0].name, "clips": ["no_such_clip"]})
        reply = next_text(ws, "reply")
        assert reply["ok"] is False and "no clip named 'no_such_clip'" in reply["message"]
        assert reply["layer"] == sample_graph.layers[0].name  # the page shows it in that layer's row


def test_pause_step_and_speed(client):
    with client.websocket_connect("/ws") as ws:
        hello(ws)
        ws.send_json({"type": "pause", "paused": True})
        assert next_text(ws, "reply")["message"] == "paused"
        assert next_text(ws, "status")["paused"] is True
        ws.send_json({"type": "step"})
        stepped = next_frame(ws)
        assert stepped[2] == 1.0  # the paused flag in the header
        assert next_text(ws, "reply")["message"] == "stepped 1 frame"
        ws.send_json({"type": "step", "frames": 3})
        frames = [next_frame(ws) for _ in range(3)]
        assert [f[0] for f in frames] == [stepped[0] + 1, stepped[0] + 2, stepped[0] + 3]
        assert next_text(ws, "reply")["message"] == "stepped 3 frames"
        ws.send_json({"type": "speed", "value": 2.5})
        assert next_text(ws, "reply")["message"] == "speed x2.5"
        ws.send_json({"type": "pause", "paused": False})
        assert next_text(ws, "reply")["message"] == "playing"
        assert next_frame(ws)[0] > frames[-1][0]


def test_download_what_played_is_a_bvh_of_the_streamed_frames(client, sample_graph):
    with client.websocket_connect("/ws") as ws:
        session = hello(ws)
        ws.send_json({"type": "pause", "paused": True})
        next_text(ws, "reply")
        ws.send_json({"type": "step", "frames": 5})
        frames = [next_frame(ws) for _ in range(5)]
        next_text(ws, "reply")
        response = client.get(session["download"])
        assert response.status_code == 200
        assert "attachment" in response.headers["content-disposition"]
        clip = parse_bvh(response.content, "played.bvh")
        assert clip.skeleton.names == sample_graph.skeleton.names
        assert clip.n_frames == int(frames[-1][0])
        j = sample_graph.skeleton.n_joints
        last = frames[-1][HEADER_FLOATS + 4 * j :].reshape(j, 3)
        assert np.allclose(clip.translations[-1, 0], last[0], atol=1e-3)
    assert client.get(session["download"]).status_code == 404  # gone with its page


def test_recorder_keeps_the_last_frames_in_order():
    recorder = Recorder(n_joints=1, capacity=3)
    for i in range(5):
        recorder.add(np.full((1, 4), i), np.full((1, 3), 10 + i))
    rotations, translations = recorder.poses()
    assert rotations[:, 0, 0].tolist() == [2, 3, 4] and translations[:, 0, 0].tolist() == [12, 13, 14]


def test_clip_player_loops_and_restarts(walk_clip):
    player = ClipPlayer(walk_clip.frames(0, 3))
    shown = [player.step()[1][0, 0].copy() for _ in range(4)]
    assert np.allclose(shown[3], shown[0]) and player.status()["Clip"].frame == 0
    assert [e.event for e in player.events] == ["start", "loop"]
    assert player.request("Clip", walk_clip.name).accepted
    assert player.step()[1] is not None and player.status()["Clip"].frame == 0
    assert not player.request("Clip", "other").accepted
    assert not player.release("Clip").accepted


# --- bad input gets an error reply, never a crash ------------------------------------------------


BAD_MESSAGES = [
    ("not json", "not JSON"),
    ("[1, 2]", "JSON object"),
    ('{"type": "fly"}', "unknown message type 'fly'"),
    ('{"no": "type"}', "unknown message type"),
    ('{"type": "request"}', "'layer' must be a name"),
    ('{"type": "request", "layer": "Full-Body", "clips": 3}', "'clips' must be"),
    ('{"type": "request", "layer": "Full-Body", "clips": []}', "'clips' must be"),
    ('{"type": "pause", "paused": "yes"}', "'paused' must be true or false"),
    ('{"type": "speed", "value": 100}', "'value' must be a number from"),
    ('{"type": "speed", "value": NaN}', "'value' must be a number from"),
    ('{"type": "step", "frames": 0}', "'frames' must be a whole number"),
    ('{"type": "script", "text": 5}', "'text' must be"),
    ('{"type": "release", "layer": "x' + "y" * 300 + '"}', "'layer' must be a name"),
]


def test_bad_messages_get_an_error_reply_and_the_session_lives_on(client):
    with client.websocket_connect("/ws") as ws:
        hello(ws)
        for text, expected in BAD_MESSAGES:
            ws.send_text(text)
            error = next_text(ws, "error")
            assert expected in error["message"], (text, error)
        ws.send_bytes(b"\x00\x01")
        assert "binary messages are not accepted" in next_text(ws, "error")["message"]
        ws.send_json({"type": "speed", "value": 1})
        assert next_text(ws, "reply")["ok"] is True
        next_frame(ws)


def test_oversized_message_is_refused(client):
    with client.websocket_connect("/ws") as ws:
        hello(ws)
        ws.send_text(json.dumps({"type": "script", "text": "a" * MAX_MESSAGE_BYTES}))
        error = next_text(ws, "error")
        assert "message too large" in error["message"] and f"{MAX_MESSAGE_BYTES:,}" in error["message"]
        next_frame(ws)


@pytest.mark.parametrize("text", [
    "[" * 8000 + "]" * 8000,
    '{"type": "pause", "paused": ' + "[" * 5000 + "]" * 5000 + "}",
    "{" * 8000,
])
def test_deeply_nested_json_is_refused_without_a_traceback(client, caplog, text):
    """JSON nested 8,000 deep would overflow the parser's recursion: it is refused before it is
    parsed, with a clear message, and the session plays on."""
    with client.websocket_connect("/ws") as ws:
        hello(ws)
        ws.send_text(text)
        error = next_text(ws, "error")
        assert "JSON nested too deeply" in error["message"] and f"at most {MAX_JSON_DEPTH}" in error["message"]
        ws.send_json({"type": "speed", "value": 1})
        assert next_text(ws, "reply")["ok"] is True
        next_frame(ws)
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR]


def test_json_depth_skips_brackets_inside_strings():
    assert json_depth('{"type": "script", "text": "[[[[[[[[[[[[{{{{{{{{\\"]]]"}') == 1
    assert json_depth('{"a": [1, {"b": [[]]}]}') == 5
    assert json_depth('["\\\\", [[]]]') == 3  # an escaped backslash ends nothing: the string closes
    assert json_depth("7") == 0
    assert json_depth("") == 0


def scanned_depth(text: str) -> int:
    """json_depth the slow way, a character at a time: a backslash skips the next character,
    quotes open and close strings, and brackets outside them count."""
    depth = deepest = 0
    inside = skip = False
    for char in text:
        if skip:
            skip = False
        elif char == "\\":
            skip = True
        elif char == '"':
            inside = not inside
        elif not inside and char in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif not inside and char in "]}":
            depth -= 1
    return deepest


@budget(200)
@given(st.text(alphabet='[]{}"\\a,:é', max_size=60))
def test_json_depth_is_what_a_character_scan_finds(text):
    assert json_depth(text) == scanned_depth(text)


def nesting(value: object) -> int:
    if isinstance(value, list):
        return 1 + max(map(nesting, value), default=0)
    if isinstance(value, dict):
        return 1 + max(map(nesting, value.values()), default=0)
    return 0


KEYS = st.text(alphabet='[]{}"\\a', max_size=4)
JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers() | st.text(alphabet='[]{}"\\ab\u2603\n', max_size=8),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(KEYS, inner, max_size=3),
    max_leaves=10,
)


@budget(200)
@given(JSON_VALUES, st.booleans())
def test_json_depth_of_json_is_how_deeply_it_nests(value, ascii_only):
    assert json_depth(json.dumps(value, ensure_ascii=ascii_only)) == nesting(value)


@pytest.mark.parametrize("frame", [
    '"' + '\\"' * 7999,  # an unterminated string of escaped quotes: 2 s with a regex for the strings
    '"' + "\\" * 8000,
    '"' * 16_000,
    "[" * 16_000,
    '{"type": "script", "text": "' + '\\"[' * 5000 + '"}',
])
def test_hostile_frames_are_checked_in_well_under_50_ms(frame):
    """Every check of a message is linear in its size: a 16 KB frame of the worst kind takes well
    under 50 ms (about 0.4 ms here), so it cannot hold up the event loop."""
    assert len(frame.encode()) <= MAX_MESSAGE_BYTES
    times = []
    for _ in range(3):
        start = time.perf_counter()
        decode(frame)
        times.append(time.perf_counter() - start)
    assert min(times) < 0.05, f"{min(times) * 1e3:.0f} ms"


# --- Motion Script --------------------------------------------------------------------------------


def test_bad_script_shows_the_caret_error(client):
    with client.websocket_connect("/ws") as ws:
        hello(ws)
        ws.send_json({"type": "script", "text": "walk_normal with with"})
        reply = next_text(ws, "reply")
        assert reply["re"] == "script" and reply["ok"] is False
        assert "column 18" in reply["message"] and "^" in reply["message"]


def test_script_names_are_checked_with_close_matches(client, sample_graph):
    root = sample_graph.layers[sample_graph.root_layer]
    clip = sample_graph.clip_names[int(root.graph.clips_present()[0])]
    with client.websocket_connect("/ws") as ws:
        hello(ws)
        ws.send_json({"type": "script", "text": clip[:-1] + "x"})
        reply = next_text(ws, "reply")
        assert reply["ok"] is False and "did you mean" in reply["message"] and clip in reply["message"]
        ws.send_json({"type": "script", "text": clip})
        reply = next_text(ws, "reply")
        assert reply["ok"] is True and f"{root.name}: {clip}" in reply["message"]


def played_from_the_script_box(client, text: str, wanted: dict[str, set[str]]) -> tuple[dict, dict]:
    """Send ``text`` from the viewer's script box: the reply, and the first status (within 10 s)
    in which each layer of ``wanted`` plays one of its clips on its own."""
    with client.websocket_connect("/ws") as ws:
        hello(ws)
        ws.send_json({"type": "script", "text": text})
        reply = next_text(ws, "reply")
        assert reply["ok"] is True, reply
        for _ in range(100):  # 10 s of status lines at most
            layers = next_text(ws, "status")["layers"]
            if all(layers[li]["mode"] == "play" and layers[li]["clip"] in clips for li, clips in wanted.items()):
                return reply, layers
    raise AssertionError(f"{text}: {sorted(wanted)} never played what was asked: {layers}")


def tagged(graph, layer: str, tag: str) -> set[str]:
    lg = graph.layers[graph.layer_index(layer)]
    return {graph.clip_names[c] for c in lg.graph.clips_present() if tag in lg.tags[c]}


def test_script_layers_motions_like_the_thesis(client, sample_graph):
    """`walk_normal with Upper-Body WAVE`: the full body walks while the upper body waves."""
    wave = {"Upper-Body": tagged(sample_graph, "Upper-Body", "WAVE")}
    reply, layers = played_from_the_script_box(client, "walk_normal with Upper-Body WAVE", wave)
    assert "Upper-Body WAVE -> Upper-Body" in reply["message"]
    assert layers["Full-Body"]["clip"] == "walk_normal"


def test_the_script_box_takes_siblings(client, sample_graph):
    """`WALK with Left-Arm WAVE, Right-Arm CALL` from the viewer: both arms play their own motion."""
    wanted = {"Left-Arm": tagged(sample_graph, "Left-Arm", "WAVE"), "Right-Arm": {"call_normal"}}
    reply, layers = played_from_the_script_box(client, "WALK with Left-Arm WAVE, Right-Arm CALL", wanted)
    assert "siblings Left-Arm and Right-Arm" in reply["message"]
    assert layers["Full-Body"]["clip"].startswith("walk_")


def test_graph_player_runs_commands_through_the_runner(sample_graph):
    player = GraphPlayer(Controller(sample_graph))
    root = sample_graph.layers[sample_graph.root_layer]
    clip = sample_graph.clip_names[int(root.graph.clips_present()[-1])]
    assert f"-> {root.name}: {clip}" in player.run_script(f"{root.name} {clip}")
    assert player.status()[root.name].pending == (clip,)
    rotations, _ = player.step()
    assert rotations.shape == (sample_graph.skeleton.n_joints, 4) and player.runner.rotations == []
    with pytest.raises(ScriptError, match="Upper-Bdy"):
        player.run_script(f"Upper-Bdy {clip}")


def test_a_checked_script_is_not_resolved_again_on_the_play_loop(sample_graph, monkeypatch):
    """A script checked on the worker thread keeps its resolution: running it (on the loop's
    thread) resolves nothing again, which took the loop ~13 ms for a 7 KB command; text that
    was not checked, or another command, is resolved as before."""
    resolved = []
    resolve = Resolver.resolve
    monkeypatch.setattr(Resolver, "resolve", lambda self, command: resolved.append(command) or resolve(self, command))
    player = GraphPlayer(Controller(sample_graph))
    root = sample_graph.layers[sample_graph.root_layer]
    clip = sample_graph.clip_names[int(root.graph.clips_present()[-1])]
    command = player.check_script(f"{root.name} {clip}")
    assert resolved == [command]
    assert f"-> {root.name}: {clip}" in player.run_script(command)
    assert resolved == [command]  # the check's resolution, played
    player.run_script(f"{root.name} {clip}")
    assert len(resolved) == 2  # text, parsed and resolved now
    player.check_script(f"{root.name} {clip}")
    player.run_script(command)  # not the command checked last
    assert len(resolved) == 4


# --- limits and safety ---------------------------------------------------------------------------


def test_sessions_are_bounded_with_a_clear_refusal(graph_app):
    with TestClient(graph_app) as client:
        with client.websocket_connect("/ws") as a, client.websocket_connect("/ws") as b:
            hello(a)
            hello(b)
            with client.websocket_connect("/ws") as c:
                hello(c)
                with client.websocket_connect("/ws") as d:
                    refusal = d.receive_json()
                    assert refusal["type"] == "refused" and "3 sessions are open" in refusal["message"]
                    with pytest.raises(WebSocketDisconnect) as closed:
                        d.receive_text()
                    assert closed.value.code == 1013
        assert graph_app.state.sessions == {}
        with client.websocket_connect("/ws") as e:  # slots are freed when tabs close
            hello(e)


def test_a_crashed_session_does_not_affect_others(graph_app):
    def explode(*_):
        raise RuntimeError("boom")

    with (
        TestClient(graph_app) as client,
        client.websocket_connect("/ws") as good,
        client.websocket_connect("/ws") as bad,
    ):
        hello(good)
        session = graph_app.state.sessions[hello(bad)["session"]]
        session.source.played = explode  # what a graph session does with each frame of the batched step
        crash = next_text(bad, "crashed")
        assert "RuntimeError: boom" in crash["message"]
        with pytest.raises(WebSocketDisconnect) as closed:
            next_text(bad)
        assert closed.value.code == 1011
        assert session.id not in graph_app.state.sessions
        before = next_frame(good)[0]
        assert next_frame(good)[0] > before
        good.send_json({"type": "speed", "value": 1.5})
        assert next_text(good, "reply")["ok"] is True


class StuckSocket:
    """A websocket whose client takes the first messages and then nothing: a send never ends."""

    def __init__(self, takes: int):
        self.takes = takes

    async def send_text(self, data: str) -> None:
        await self.send_bytes(data.encode())

    async def send_bytes(self, data: bytes) -> None:
        if self.takes <= 0:
            await anyio.sleep_forever()
        self.takes -= 1

    async def receive(self) -> dict:
        await anyio.sleep_forever()


def test_a_client_that_takes_no_message_is_given_up_after_the_send_timeout(sample_graph, monkeypatch):
    monkeypatch.setattr(app_module, "SEND_TIMEOUT", 0.3)

    async def main() -> float:
        crowd = Crowd(sample_graph)
        stepper = Stepper(sample_graph.fps, LoopClock(), crowd)
        player = GraphPlayer(crowd.add())
        session = Session(player, sample_graph.skeleton, sample_graph.fps)
        async with anyio.create_task_group() as tasks:
            tasks.start_soon(stepper.run)
            start = anyio.current_time()
            with anyio.fail_after(10), pytest.raises(ExceptionGroup) as ended:
                await app_module._run(StuckSocket(takes=5), session, stepper, anyio.CapacityLimiter(1))
            tasks.cancel_scope.cancel()
        assert ended.value.subgroup(app_module._Stalled) is not None
        return anyio.current_time() - start

    assert anyio.run(main) < 0.3 + 1.0


def test_two_connections_have_independent_state(client):
    info = client.get("/api/info").json()
    root, clips = root_and_other_clip(info)
    with client.websocket_connect("/ws") as a, client.websocket_connect("/ws") as b:
        assert hello(a)["session"] != hello(b)["session"]
        a.send_json({"type": "pause", "paused": True})
        next_text(a, "reply")
        start = next_text(a, "status")["layers"][root]["clip"]
        target = next(c for c in clips if c != start)
        a.send_json({"type": "request", "layer": root, "clips": [target]})
        assert next_text(a, "status")["layers"][root]["pending"] == [target]
        status_b = next_text(b, "status")
        assert status_b["paused"] is False and status_b["layers"][root]["pending"] is None


@pytest.mark.parametrize("path", [
    "/static/../pyproject.toml",
    "/static/%2e%2e/%2e%2e/%2e%2e/pyproject.toml",
    "/static/..%2f..%2f..%2fpyproject.toml",
    "/static//etc/passwd",
    "/static/%2fetc%2fpasswd",
    "/api/sessions/..%2f..%2fpyproject.toml/played.bvh",
    "/api/sessions/..%2f..%2fpyproject.toml/events.json",
    "/etc/passwd",
])
def test_no_path_outside_the_package_is_served(client, path):
    response = client.get(path)
    assert response.status_code == 404
    assert "root:" not in response.text and "[project]" not in response.text


def test_no_route_takes_a_file_path(graph_app):
    """The only files served are the package's static ones; no route names a file to open."""
    paths = sorted(getattr(route, "path", "") for route in graph_app.routes)
    sessions = ["/api/sessions/{session_id}/events.json", "/api/sessions/{session_id}/played.bvh"]
    assert paths == ["/", "/api/info", *sessions, "/static", "/ws"]


def test_cross_site_pages_cannot_open_a_session(client):
    with pytest.raises(WebSocketDisconnect) as refused, client.websocket_connect(
        "/ws", headers={"origin": "http://evil.example"}
    ):
        pass
    assert refused.value.code == 1008
    with client.websocket_connect("/ws", headers={"origin": "http://testserver"}) as ws:
        hello(ws)


LOOPBACK_HOSTS = ["127.0.0.1:8000", "127.0.0.1", "127.4.5.6:8000", "localhost:8000", "localhost", "LocalHost.",
                  "[::1]:8000", "[::1]"]
FOREIGN_HOSTS = ["evil.example", "evil.example:8000", "127.0.0.1.evil.example", "localhost.evil.example:8000",
                 "[::2]:8000", "[::1].evil.example", "10.0.0.1:8000", "0.0.0.0:8000", "127.0.0.1:x", ""]


@pytest.fixture(scope="module")
def loopback_app(sample_graph_path):
    return create_app(graph_path=sample_graph_path, loopback_only=True, clock=Clocks())


@pytest.mark.parametrize("host", LOOPBACK_HOSTS)
def test_loopback_server_answers_every_loopback_host(loopback_app, host):
    with TestClient(loopback_app) as client:
        assert client.get("/api/info", headers={"host": host}).status_code == 200
        with client.websocket_connect("/ws", headers={"host": host}) as ws:
            hello(ws)


@pytest.mark.parametrize("host", FOREIGN_HOSTS)
def test_loopback_server_refuses_foreign_host_names(loopback_app, host):
    """DNS rebinding: a foreign name pointed at 127.0.0.1 still arrives as its own Host."""
    with TestClient(loopback_app) as client:
        response = client.get("/api/info", headers={"host": host})
        assert response.status_code == 400 and response.text == "Invalid host header"
        with pytest.raises(WebSocketDisconnect) as refused, client.websocket_connect("/ws", headers={"host": host}):
            pass
        assert refused.value.code == 1008
        assert loopback_app.state.sessions == {}


@pytest.mark.parametrize(("host", "loopback"), [
    ("127.0.0.1", True), ("127.0.0.2", True), ("::1", True), ("[::1]", True), ("localhost", True),
    ("0.0.0.0", False), ("::", False), ("192.168.1.5", False), ("example.org", False),
])
def test_binding_a_loopback_address_turns_the_host_guard_on(host, loopback):
    assert is_loopback(host) is loopback


def test_create_app_needs_exactly_one_readable_file(tmp_path, sample_graph_path):
    with pytest.raises(ValueError):
        create_app()
    with pytest.raises(ValueError):
        create_app(graph_path=sample_graph_path, bvh_path=WALK_BVH)
    with pytest.raises(MlmgError, match="no such graph file"):
        create_app(graph_path=tmp_path / "missing.mlmg")
    with pytest.raises(MlmgError, match="cannot read the file"):
        create_app(bvh_path=tmp_path / "missing.bvh")


def test_busy_port_is_a_clear_error():
    with socket.create_server(("127.0.0.1", 0)) as taken:
        port = taken.getsockname()[1]
        with pytest.raises(MlmgError, match=f"cannot listen on 127.0.0.1:{port}.*--port"):
            _listen("127.0.0.1", port)


# --- mlmg view: one BVH file as a one-layer source -----------------------------------------------


def test_view_mode_plays_the_file_and_loops(tmp_path):
    app = create_app(bvh_path=WALK_BVH, clock=Clocks())
    with TestClient(app) as client:
        info = client.get("/api/info").json()
        assert info["mode"] == "bvh" and info["script"] is False
        assert info["layers"] == [{"name": "Clip", "parent": -1, "joints": list(range(22)),
                                   "clips": [{"name": WALK_BVH.stem, "tags": []}]}]
        with client.websocket_connect("/ws") as ws:
            hello(ws)
            ws.send_json({"type": "script", "text": "walk"})
            assert "needs a motion graph" in next_text(ws, "reply")["message"]
            ws.send_json({"type": "pause", "paused": True})
            next_text(ws, "reply")
            ws.send_json({"type": "request", "layer": "Clip", "clips": [WALK_BVH.stem]})
            assert next_text(ws, "reply")["ok"] is True
            ws.send_json({"type": "step", "frames": 2})
            frames = [next_frame(ws) for _ in range(2)]
            assert next_text(ws, "status")["layers"]["Clip"]["frame"] == 1
            clip = load_bvh(WALK_BVH)
            j = clip.skeleton.n_joints
            got = frames[1][HEADER_FLOATS + 4 * j :].reshape(j, 3)
            assert np.allclose(got, clip.translations[1], atol=1e-3)


def test_every_tab_plays_with_the_servers_settings(sample_graph_path):
    """`mlmg serve --set ...`: the settings reach each tab's controller."""
    settings = Settings(blending="inertialize", fade_in_seconds=1.0)
    app = create_app(graph_path=sample_graph_path, settings=settings)
    with TestClient(app) as client, client.websocket_connect("/ws") as ws:
        hello(ws)
        next_frame(ws)
        [session] = app.state.sessions.values()
        assert session.source.controller.settings == settings
