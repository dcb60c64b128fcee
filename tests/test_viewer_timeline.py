"""The viewer's timeline in the real browser of test_viewer_browser: after a few commands its
lanes are the ones `mlmg plot timeline` makes from the server's event log of the tab (its
events.json), and a press on the lanes shows the pose the server streamed at that moment, held
until "Live"; a press while playing pauses, and "Live" plays again.
"""

from __future__ import annotations

import json
from collections.abc import Iterator

import numpy as np
import pytest
from test_viewer_browser import (  # noqa: F401 - browser, context, graph_url: fixtures (they wait for `servers`)
    Server,
    Tab,
    browser,
    context,
    expect,
    graph_url,
    played,
    pytestmark,
)

from mlmg.apps.timeline import timeline

LANE_PITCH, LANE_MIDDLE = 24, 10  # timeline.js: a lane and its gap, and a lane's middle, in px


@pytest.fixture(scope="module")
def servers(sample_graph_path) -> Iterator[dict[str, Server]]:
    started = {"serve": Server("serve", sample_graph_path)}
    yield started
    started["serve"].stop()


def run(tab: Tab, command: str) -> None:
    """Run a command while paused, then play: no frame is streamed while the server checks it (a
    first command loads the parser, which on a starved machine held the stream past its send timeout)."""
    tab.toggle_pause(True)
    tab.page.fill("#script-input", command)
    tab.page.press("#script-input", "Enter")
    expect(tab.page.locator("#script-result")).to_contain_text(command, timeout=60_000)
    tab.toggle_pause(False)


def wait_for(tab: Tab, layer: str, start: str, timeout: float = 120_000) -> None:
    """Until the layer's status line starts with ``start`` with nothing pending."""
    tab.page.wait_for_function(
        """([row, start]) => {
             const text = document.querySelector(`.layer[data-layer='${row}'] .status`).textContent;
             return text.startsWith(start) && !text.includes('pending');
           }""",
        arg=[layer, start],
        timeout=timeout,
    )


def server_lanes(tab: Tab, start: float, end: float) -> tuple[dict, dict[str, list]]:
    """The tab's events file as the server gives it, and its lanes over [start, end] by mlmg.apps.timeline."""
    href = tab.page.locator("#timeline-events").evaluate("a => a.href")
    response = tab.page.request.get(href)
    assert response.ok
    doc = json.loads(response.body())
    tl = timeline([(la["name"], la["parent"]) for la in doc["layers"]], doc["events"], doc["seconds"])
    lanes = {
        lane.name: [(max(s.start, start), min(s.end, end), s.clip, s.own) for s in lane.segments
                    if s.end > start and s.start < end]  # fmt: skip
        for lane in tl.lanes
    }
    return doc, lanes


@pytest.fixture()
def tab(request) -> Tab:  # noqa: ANN001 - pytest's request
    """A tab of the module's serve (the imported fixtures, by name: they are this module's too)."""
    return Tab(request.getfixturevalue("context"), request.getfixturevalue("graph_url"))


def test_lanes_match_the_event_log_and_scrubbing_shows_the_pose_of_then(tab):
    run(tab, "walk_normal with Upper-Body guide_normal")
    wait_for(tab, "Upper-Body", "play · guide_normal ·")
    run(tab, "walk_proud")  # hands Upper-Body back: it follows again
    wait_for(tab, "Full-Body", "play · walk_proud ·")
    wait_for(tab, "Upper-Body", "follows")
    tab.toggle_pause(True)
    # the pause's reply came after every frame made: the page has all it will get
    page = tab.page.evaluate("() => mlmgViewer.timeline()")
    doc, lanes = server_lanes(tab, max(page["from"], 0.0), page["now"])
    assert page["now"] == pytest.approx(doc["seconds"], abs=1e-3)
    drawn = {lane["name"]: [(s["start"], s["end"], s["clip"], s["own"]) for s in lane["segments"]]
             for lane in page["lanes"]}  # fmt: skip
    assert list(drawn) == list(lanes) == ["Full-Body", "Upper-Body", "Left-Arm", "Right-Arm"]
    for name, segments in lanes.items():
        assert len(drawn[name]) == len(segments), f"{name}: page {drawn[name]}, server {segments}"
        for (a0, a1, clip, own), (b0, b1, b_clip, b_own) in zip(drawn[name], segments, strict=True):
            assert (clip, own) == (b_clip, b_own) and a0 == pytest.approx(b0, abs=2e-3) and a1 == pytest.approx(
                b1, abs=2e-3
            ), f"{name}: page {drawn[name]}, server {segments}"
    upper = lanes["Upper-Body"]
    guide = next(s for s in upper if s[2] == "guide_normal" and s[3])
    assert any(not own for *_, own in upper[upper.index(guide):])  # it followed again after the release
    assert [c["text"] for c in page["commands"]][-2:] == ["walk_normal with Upper-Body guide_normal", "walk_proud"]

    # scrub to the middle of the Upper-Body's guide_normal: the pose then, as the server streamed it
    live_frame, live_joints = tab.shown()
    t = (guide[0] + guide[1]) / 2
    area = page["area"]
    x = area["left"] + (t - page["from"]) / 30.0 * area["width"]
    tab.page.mouse.click(x, area["top"] + LANE_PITCH + LANE_MIDDLE)
    tab.page.wait_for_function("() => mlmgViewer.timeline().held !== null && mlmgViewer.shown().frame < "
                               f"{live_frame}", timeout=20_000)  # fmt: skip
    held = tab.page.evaluate("() => mlmgViewer.timeline().held")
    assert held == pytest.approx(t, abs=30.0 / area["width"] * 1.5)  # within a pixel or two of the press
    pose = tab.page.evaluate("() => mlmgViewer.shown()")
    fps = doc["fps"]
    assert pose["time"] - 1 / fps - 1e-4 <= held < pose["time"] + 1e-4  # the frame on screen at that time
    clip = played(tab)
    frame = int(pose["frame"])
    np.testing.assert_allclose(np.array(pose["joints"]), clip.positions()[frame - 1], atol=0.01)
    assert np.abs(np.array(pose["joints"]) - live_joints).max() > 1.0  # a past pose, not the live one
    tab.page.click("#timeline-live")
    tab.wait_for_frame(live_frame)
    assert tab.shown()[0] == live_frame and "paused" in tab.page.locator("#clock").inner_text()

    # a press while playing pauses; Live plays again
    tab.toggle_pause(False)
    tab.page.mouse.click(x, area["top"] + LANE_MIDDLE)
    expect(tab.page.locator("#clock")).to_contain_text("paused", timeout=20_000)
    tab.page.click("#timeline-live")
    expect(tab.page.locator("#clock")).not_to_contain_text("paused", timeout=20_000)
    assert tab.errors == []
