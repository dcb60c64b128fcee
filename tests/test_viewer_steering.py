"""Steering from the viewer: goal, stick and stop messages reach the session's controller (and bad
ones are refused with a reply, never a traceback), and in a real headless Chromium a held key
turns the figure toward the asked direction and a click on the ground sends it there.

Times in the browser tests are the server's motion time (the pose header's clock, and the time of
the "goal" event the stick's arrival logs), so a loaded machine, which plays the frames late,
does not change what is measured; only the waits for them take longer.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Iterator

import numpy as np
import pytest
from fastapi.testclient import TestClient
from test_viewer_browser import CHROMIUM, CHROMIUM_ARGS, Server, Tab, expect, sync_api
from test_viewer_browser import pytestmark as browser_marks

from mlmg.apps.server import create_app
from mlmg.apps.server.session import MAX_PATH_POINTS, GraphPlayer, Session
from mlmg.runtime.controller import Controller
from mlmg.runtime.steering.goal import PathGoal, PointGoal, Stick


def browser_only(test):  # noqa: ANN001, ANN201 - the marks of test_viewer_browser's tests
    for mark in browser_marks:
        test = mark(test)
    return test


def next_text(ws, want: str, limit: int = 600) -> dict:
    """The next text message of type ``want``, skipping pose frames and other messages."""
    for _ in range(limit):
        message = ws.receive()
        if message.get("text") is not None and json.loads(message["text"])["type"] == want:
            return json.loads(message["text"])
    raise AssertionError(f"no {want!r} message within {limit} messages")


@pytest.fixture(scope="module")
def graph_app(sample_graph_path):
    return create_app(graph_path=sample_graph_path, max_sessions=2)


def controller_of(app, session_id: str) -> Controller:
    source = app.state.sessions[session_id].source
    assert isinstance(source, GraphPlayer)
    return source.controller


def test_goal_stick_and_stop_messages_reach_the_controller(graph_app):
    with TestClient(graph_app) as client, client.websocket_connect("/ws") as ws:
        c = controller_of(graph_app, next_text(ws, "hello")["session"])
        ws.send_text(json.dumps({"type": "goal", "x": 300.0, "z": -120, "id": 1}))
        reply = next_text(ws, "reply")
        assert (reply["re"], reply["id"], reply["ok"]) == ("goal", 1, True)
        assert isinstance(c.steering.goal, PointGoal) and c.steering.goal.target == (300.0, -120.0)
        steering = next_text(ws, "status")["layers"]["Full-Body"]["steering"]
        assert (steering["kind"], steering["target"], steering["reached"]) == ("point", [300.0, -120.0], False)
        assert len(steering["planned"]) >= 4  # from the root, at least the 1/3, 2/3 and 1 s ahead of it

        ws.send_text(json.dumps({"type": "goal", "points": [[100, 0], [200, 300]]}))
        assert next_text(ws, "reply")["ok"]
        assert isinstance(c.steering.goal, PathGoal)
        np.testing.assert_array_equal(c.steering.goal.points[1:], [[100, 0], [200, 300]])  # after the root's point

        ws.send_text(json.dumps({"type": "stick", "x": 0, "z": -2, "speed": 0.5}))
        assert next_text(ws, "reply")["ok"]
        goal = c.steering.goal
        assert isinstance(goal, Stick) and goal.direction == (0.0, -1.0) and goal.speed > 0

        ws.send_text(json.dumps({"type": "stop"}))
        assert next_text(ws, "reply")["message"] == "Full-Body: not steered"
        assert c.steering.goal is None
        assert next_text(ws, "status")["layers"]["Full-Body"]["steering"] is None


BAD = [
    ('{"type": "goal", "x": NaN, "z": 0}', "'x' must be a finite number"),
    ('{"type": "goal", "x": 0, "z": Infinity}', "'z' must be a finite number"),
    ('{"type": "goal", "x": 1e400, "z": 0}', "'x' must be a finite number"),
    ('{"type": "goal", "x": 1e30, "z": 0}', "at most 1e+07"),
    ('{"type": "goal", "x": "3", "z": 0}', "'x' must be a finite number"),
    ('{"type": "goal", "x": true, "z": 0}', "'x' must be a finite number"),
    ('{"type": "goal", "x": 3}', "'z' must be a finite number"),
    ('{"type": "goal", "x": [1, 2], "z": {"a": 1}}', "'x' must be a finite number"),
    ('{"type": "goal", "points": []}', f"1 to {MAX_PATH_POINTS} ground points"),
    ('{"type": "goal", "points": "0,0"}', "ground points"),
    (json.dumps({"type": "goal", "points": [[1, 2]] * (MAX_PATH_POINTS + 1)}), "ground points"),
    ('{"type": "goal", "points": [[1, 2, 3]]}', "must be [x, z]"),
    ('{"type": "goal", "points": [[1, NaN]]}', "must be [x, z]"),
    ('{"type": "stick", "x": 1, "z": 0, "speed": 2}', "'speed' must be a number from 0"),
    ('{"type": "stick", "x": 1, "z": 0, "speed": -0.5}', "'speed' must be a number from 0"),
    ('{"type": "stick", "x": 1, "z": 0, "speed": NaN}', "'speed' must be a number from 0"),
    ('{"type": "stick", "x": 1, "z": 0}', "'speed' must be a number from 0"),
    ('{"type": "stick", "x": 0, "z": 0, "speed": 1}', "not both 0"),
    ('{"type": "stick", "x": -1e300, "z": 1, "speed": 1}', "at most 1e+07"),
]


def test_bad_steering_messages_are_refused_without_a_traceback(graph_app, caplog):
    caplog.set_level(logging.WARNING)
    with TestClient(graph_app) as client, client.websocket_connect("/ws") as ws:
        c = controller_of(graph_app, next_text(ws, "hello")["session"])
        for text, why in BAD:
            ws.send_text(text)
            error = next_text(ws, "error")
            assert error["re"] == json.loads(text.replace("NaN", "0").replace("Infinity", "0"))["type"], text
            assert why in error["message"], (text, error["message"])
            assert c.steering.goal is None, text  # nothing reached the controller
        ws.send_text(json.dumps({"type": "goal", "x": 10, "z": 10}))  # and the session lives on
        assert next_text(ws, "reply")["ok"]
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR or r.exc_info]


def test_a_goal_has_a_root_that_stands_walk_first(sample_graph):
    """Steering chooses among the clips asked: a root asked to bow is asked to walk by a click."""
    player = GraphPlayer(Controller(sample_graph, start="bow_normal"))
    session = Session(player, sample_graph.skeleton, sample_graph.fps)
    player.controller.request("Full-Body", "bow_normal")
    session.handle({"type": "goal", "x": 500.0, "z": 0.0})
    pending = player.controller.status()["Full-Body"].pending
    tags = sample_graph.layers[sample_graph.root_layer].tags
    assert pending and all("WALK" in tags[sample_graph.clip_index(name)] for name in pending)


def test_a_bvh_viewer_refuses_steering_with_a_reply(walk_clip):
    from mlmg.apps.server.session import ClipPlayer

    session = Session(ClipPlayer(walk_clip), walk_clip.skeleton, walk_clip.fps)
    reply = session.handle({"type": "stick", "x": 1, "z": 0, "speed": 1})[0]
    assert (reply["type"], reply["ok"]) == ("reply", False)
    assert "steering needs a motion graph" in reply["message"]


# --- in Chromium ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def chromium(sample_graph_path) -> Iterator[tuple[object, str]]:
    """One ``serve`` of the sample graph and one Chromium for the module: (browser, the page's address)."""
    server = Server("serve", sample_graph_path)
    try:
        url = server.url
        with sync_api.sync_playwright() as p:
            launched = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
            yield launched, url
            launched.close()
    finally:
        server.stop()


@pytest.fixture()
def tab(chromium) -> Iterator[Tab]:
    launched, url = chromium
    ctx = launched.new_context(viewport={"width": 1000, "height": 640})
    yield Tab(ctx, url)
    ctx.close()


def wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def traced(tab: Tab, until: float, wall_seconds: float = 120.0) -> tuple[np.ndarray, list[np.ndarray]]:
    """(motion times, joints) of every frame the page received since ``mlmgViewer.trace``, once
    one at motion time ``until`` is in; fails after ``wall_seconds``."""
    tab.page.wait_for_function(
        f"() => mlmgViewer.traced().some((p) => p.time >= {until})", timeout=wall_seconds * 1000, polling=250
    )
    poses = tab.page.evaluate("() => mlmgViewer.traced()")
    return np.array([p["time"] for p in poses]), [np.array(p["joints"]) for p in poses]


def figure_heading(joints: np.ndarray, names: list[str]) -> float:
    """Which way the drawn figure faces (radians about +Y, 0 facing +Z): across its hips, left to
    right, turned a quarter about +Y."""
    across = joints[names.index("UpperLeg_L")] - joints[names.index("UpperLeg_R")]
    return math.atan2(-across[2], across[0])


def event_time(tab: Tab, event: str) -> float:
    """The server's time of the newest event of that kind, as the page lists it."""
    item = tab.page.locator(f"#events li.ev-{event}").first
    expect(item).to_be_visible(timeout=30_000)
    return float(item.inner_text().split()[0])


@browser_only
def test_holding_a_key_turns_the_figure_toward_the_asked_direction(tab):
    names = tab.page.evaluate("() => fetch('/api/info').then(r => r.json()).then(i => i.skeleton.names)")
    tab.page.evaluate("() => { document.activeElement?.blur(); mlmgViewer.trace(3000); }")
    start = tab.page.evaluate("() => mlmgViewer.shown().time")
    tab.page.wait_for_function(f"() => mlmgViewer.traced().some((p) => p.time >= {start + 0.5})", timeout=60_000)
    tab.page.keyboard.down("d")
    try:
        tab.page.wait_for_function("() => mlmgViewer.stick() !== null", timeout=30_000)
        asked = tab.page.evaluate("() => mlmgViewer.stick()")
        pressed = event_time(tab, "goal")  # when the stick reached the server, on its clock
        times, joints = traced(tab, pressed + 2.0)
    finally:
        tab.page.keyboard.up("d")
    want = math.atan2(asked[0], asked[1])
    error = np.degrees([abs(wrap(figure_heading(j, names) - want)) for j in joints])
    at_press = error[(times > pressed - 0.2) & (times <= pressed)]
    assert at_press.size and at_press.mean() > 60.0, f"the key asks for a real turn: {at_press.mean():.0f} degrees"
    # the hips sway some 10 degrees either way in a walk: the margins are wider than that. The
    # issue asks for the turn to begin within 0.35 s and come within 20 degrees within 1.0 s
    # (medians; p90 1.5 s); one press is held to the p90 and a margin for the sway
    later = times > pressed
    began = np.append(times[later][error[later] < at_press.mean() - 15.0], np.inf)[0] - pressed
    close = np.append(times[later][error[later] < 20.0], np.inf)[0] - pressed
    assert began <= 0.35, f"the turn began {began:.2f} s after the key"
    assert close <= 1.5, f"the figure came within 20 degrees {close:.2f} s after the key"
    kept = error[(times >= pressed + 1.5) & (times <= pressed + 2.0)]
    assert kept.size and kept.max() < 25.0, f"1.5-2 s after the key the figure was up to {kept.max():.0f} degrees off"
    print(  # pytest -s shows them: the guide's figures
        f"a {at_press.mean():.0f} degree turn: began {began:.2f} s and within 20 degrees {close:.2f} s "
        "after the stick reached the server"
    )
    expect(tab.layer("Full-Body").locator(".status")).to_contain_text("steered: standing", timeout=60_000)
    assert tab.errors == []


@browser_only
def test_a_click_on_the_ground_sends_the_figure_there(tab):
    pelvis = tab.page.evaluate("() => fetch('/api/info').then(r => r.json()).then(i => i.skeleton.pelvis)")
    tab.page.keyboard.press("f")  # the camera stays put: the pixel clicked shows the point looked up
    expect(tab.page.locator("#follow")).to_have_attribute("aria-pressed", "false")
    box = tab.page.locator("#view canvas").bounding_box()
    root = tab.shown()[1][pelvis]
    # a pixel on the left half whose ground point lies 2.5 to 4 m from the figure
    pixels = [(box["x"] + box["width"] * u, box["y"] + box["height"] * v) for v in (0.5, 0.6, 0.7) for u in (0.1, 0.25)]
    for x, y in pixels:
        target = tab.page.evaluate(f"() => mlmgViewer.ground({x}, {y})")
        if target is not None and 250.0 <= math.hypot(root[0] - target[0], root[2] - target[1]) <= 400.0:
            break
    else:
        raise AssertionError("no pixel of the view shows the ground 2.5-4 m from the figure")
    tab.page.mouse.click(x, y)
    status = tab.layer("Full-Body").locator(".status")
    expect(status).to_contain_text("steered to", timeout=30_000)

    expect(status).to_contain_text("steered: arrived", timeout=90_000)
    root = tab.shown()[1][pelvis]
    distance = math.hypot(root[0] - target[0], root[2] - target[1])
    # the server's root stops within 50 cm (test_steering); the pelvis drawn sways in the standing clip
    assert distance < 80.0, f"it stopped {distance:.0f} cm from the click, 250-400 cm away at first"
    assert tab.errors == []


@browser_only
def test_a_gamepad_stick_steers_relative_to_the_view(chromium):
    """The Gamepad API's left stick pushed right asks for the camera's right on the ground, at
    the share it is pushed; back in its dead zone, the character stands."""
    launched, url = chromium
    ctx = launched.new_context(viewport={"width": 1000, "height": 640})
    # a pad whose left stick the test moves: navigator.getGamepads() is what the page reads
    ctx.add_init_script("""
        window.testPad = { axes: [0, 0], buttons: [], connected: true, id: "test pad", index: 0 };
        navigator.getGamepads = () => [window.testPad];
    """)
    tab = Tab(ctx, url)
    try:
        tab.page.evaluate("() => { window.testPad.axes = [0.6, 0]; }")
        tab.page.wait_for_function("() => mlmgViewer.stick() !== null", timeout=30_000)
        status = tab.layer("Full-Body").locator(".status")
        expect(status).to_contain_text("steered by the stick", timeout=30_000)
        forward = tab.page.evaluate("() => mlmgViewer.forward()")
        stick = tab.page.evaluate("() => mlmgViewer.stick()")
        np.testing.assert_allclose(stick, [-forward[1], forward[0]], atol=0.02)  # the view's right
        tab.page.evaluate("() => { window.testPad.axes = [0.1, 0.05]; }")  # inside the dead zone
        expect(status).to_contain_text("steered: standing", timeout=60_000)
        assert tab.errors == []
    finally:
        ctx.close()


@browser_only
def test_shift_clicks_lay_a_path_that_is_drawn_and_the_camera_follows_when_asked(tab):
    follow = tab.page.locator("#follow")
    expect(follow).to_have_attribute("aria-pressed", "true")
    follow.click()  # the camera stays put from here, so a pixel shows the same ground point
    expect(follow).to_have_attribute("aria-pressed", "false")
    canvas = tab.page.locator("#view canvas")
    box = canvas.bounding_box()
    camera = tab.page.evaluate("() => mlmgViewer.camera()")
    clicked = []
    for u in (0.3, 0.6):
        x, y = box["width"] * u, box["height"] * 0.85
        clicked.append(tab.page.evaluate(f"() => mlmgViewer.ground({box['x'] + x}, {box['y'] + y})"))
        canvas.click(position={"x": x, "y": y}, modifiers=["Shift"])
    status = tab.layer("Full-Body").locator(".status")
    expect(status).to_contain_text("steered along 3 points", timeout=30_000)  # from the root, through both
    drawn = tab.page.evaluate("() => mlmgViewer.paths()")
    assert len(drawn["asked"]) == 3 and len(drawn["planned"]) >= 4
    np.testing.assert_allclose(drawn["asked"][1:], clicked, atol=0.5)
    assert tab.page.evaluate("() => mlmgViewer.camera()") == camera  # the figure walked, the camera did not
    follow.click()
    frame = tab.shown()[0]
    tab.wait_for_frame(frame + 15)
    moved = np.subtract(tab.page.evaluate("() => mlmgViewer.camera()"), camera)
    assert np.hypot(moved[0], moved[2]) > 10.0 and abs(moved[1]) < 1e-6  # after the figure, over the ground
    assert tab.errors == []
