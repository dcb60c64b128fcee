"""The viewer in a real browser: Debian's headless Chromium driven by Playwright, against
`serve` and `view` running as real servers (uvicorn, in a subprocess) on the sample graph.

One browser and one server of each kind serve the whole module; each test has its own tab
(its own session). Nothing waits a fixed time: every wait is for a condition on the page.
Software WebGL makes a playing page slow to drive, so tests that do not need motion pause
first (the space key), which stops the drawing.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import httpx2 as httpx
import numpy as np
import pytest
from conftest import REPO, SAMPLES

import mlmg
from mlmg.motion.bvh import parse_bvh

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]
ARTIFACTS = REPO / "test-artifacts"
WALK_BVH = SAMPLES / "dataset-1_walk_normal_001.bvh"

pytestmark = [
    pytest.mark.browser,
    pytest.mark.long,
    # CI sets MLMG_REQUIRE_BROWSER, so there a missing Chromium fails instead of skipping
    pytest.mark.skipif(
        not CHROMIUM.exists() and not os.environ.get("MLMG_REQUIRE_BROWSER"),
        reason="needs Chromium at /usr/bin/chromium (apt-get install chromium)",
    ),
]
if os.environ.get("MLMG_REQUIRE_BROWSER"):
    from playwright import sync_api  # required: a missing package fails too, it does not skip
else:
    sync_api = pytest.importorskip("playwright.sync_api", reason="needs the playwright package (pip install -e .[dev])")
expect = sync_api.expect


class Server:
    """``mlmg.apps.server.launch.<command>(path, port=0)`` in a subprocess; it starts at once and
    ``url`` waits for the address it prints."""

    def __init__(self, command: str, path: Path):
        code = f"import sys; from mlmg.apps.server.launch import {command}; {command}(sys.argv[1], port=0)"
        self.proc = subprocess.Popen([sys.executable, "-c", code, str(path)], stdout=subprocess.PIPE, text=True)
        self._url: str | None = None

    @property
    def url(self) -> str:
        if self._url is None:
            line = self.proc.stdout.readline()
            assert "http://127.0.0.1:" in line, f"the server did not start: {line!r}"
            self._url = line.split(": ", 1)[1].split()[0]
        return self._url

    def stop(self) -> None:
        self.proc.terminate()
        self.proc.wait(timeout=10)


@pytest.fixture(scope="module")
def servers(sample_graph_path) -> Iterator[dict[str, Server]]:
    """Both servers of the module, started together (each spends a second or two importing and
    loading before it listens), before the browser launches."""
    started = {"serve": Server("serve", sample_graph_path), "view": Server("view", WALK_BVH)}
    yield started
    for server in started.values():
        server.stop()


@pytest.fixture(scope="module")
def graph_url(servers) -> str:
    return servers["serve"].url


@pytest.fixture(scope="module")
def bvh_url(servers) -> str:
    return servers["view"].url


@pytest.fixture(scope="module")
def browser(servers):
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        yield b
        b.close()


class Tab:
    """A page with every console error and uncaught exception collected."""

    def __init__(self, context, url: str, *, wait: bool = True):
        self.errors: list[str] = []
        self.page = context.new_page()
        self.page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.goto(url)
        if wait:
            self.wait_live()

    def wait_live(self) -> None:
        """Until the page is connected and has its first pose. Waits here are for what a page shows
        eventually (a loaded machine may take long), never a bar on how soon."""
        expect(self.page.locator("#conn")).to_have_text("live", timeout=90_000)
        expect(self.page.locator("#download")).not_to_have_class(re.compile(r"\bdisabled\b"), timeout=90_000)

    def layer(self, name: str):
        return self.page.locator(f".layer[data-layer='{name}']")

    def status(self, name: str) -> str:
        return self.layer(name).locator(".status").inner_text()

    def clock(self) -> float:
        return float(self.page.locator("#clock").inner_text().split()[0])

    def shown(self) -> tuple[int, np.ndarray]:
        """The frame count of the pose on screen and its joints' world positions (J, 3)."""
        pose = self.page.evaluate("() => mlmgViewer.shown()")
        return int(pose["frame"]), np.array(pose["joints"])

    def wait_for_frame(self, frame: int) -> None:
        """Until the page has drawn the pose with this frame count or a later one."""
        self.page.wait_for_function(f"() => mlmgViewer.shown().frame >= {frame}", timeout=90_000)

    def toggle_pause(self, paused: bool) -> None:
        """The space key (no button to wait for), then the clock says so."""
        self.page.evaluate("() => document.activeElement?.blur()")  # a focused button takes the key itself
        self.page.keyboard.press(" ")
        clock = expect(self.page.locator("#clock"))
        (clock.to_contain_text if paused else clock.not_to_contain_text)("paused", timeout=20_000)

    def click_clip(self, layer: str, clip: str) -> None:
        self.layer(layer).locator(f"button.clip[data-clip='{clip}']").click()

    def wait_until_playing(self, layer: str, clip: str, timeout: float = 90_000) -> None:
        """Until the layer plays ``clip`` on its own with nothing pending (motion time is real time)."""
        self.page.wait_for_function(
            """([row, clip]) => {
                 const text = document.querySelector(`.layer[data-layer='${row}'] .status`).textContent;
                 return text.startsWith(`play · ${clip} ·`) && !text.includes('pending');
               }""",
            arg=[layer, clip],
            timeout=timeout,
        )


@pytest.fixture()
def context(browser):
    # small enough that software WebGL draws quickly, large enough for the panel beside the view
    ctx = browser.new_context(viewport={"width": 1000, "height": 640})
    yield ctx
    ctx.close()


@pytest.fixture(scope="module")
def info(graph_url) -> dict:
    return httpx.get(graph_url + "api/info").json()


def root_layer(info: dict) -> dict:
    return next(layer for layer in info["layers"] if layer["parent"] < 0)


def other_clip(layer: dict, status: str) -> str:
    """A clip of the layer that is not the one its status line shows."""
    current = status.split(" · ")[1]
    return next(c["name"] for c in layer["clips"] if c["name"] != current)


def shown_clip(status: str) -> str:
    """The clip a status line shows ("play · walk_normal · frame 12 ..."), also for a following layer."""
    return status.split(" · ")[1]


def played(tab: Tab) -> mlmg.Clip:
    """What the tab's session streamed, downloaded as the page offers it."""
    response = tab.page.request.get(tab.page.locator("#download").evaluate("a => a.href"))
    assert response.ok
    return parse_bvh(response.body(), "played.bvh")


def test_page_loads_with_every_layer_and_no_console_errors(context, graph_url, info):
    tab = Tab(context, graph_url)
    first, _ = tab.shown()
    tab.wait_for_frame(first + 30)  # a second of motion drawn, with whatever errors it raises
    tab.toggle_pause(True)
    for layer in info["layers"]:
        row = tab.layer(layer["name"])
        expect(row.locator(".status")).to_contain_text("frame")
        buttons = row.locator("button.clip")
        expect(buttons).to_have_count(len(layer["clips"]))
        assert buttons.evaluate_all("bs => bs.map(b => b.dataset.clip)") == [c["name"] for c in layer["clips"]]
        tags = {t for c in layer["clips"] for t in c["tags"]}
        expect(row.locator("button.tag")).to_have_count(len(tags))
    expect(tab.page.locator("#view canvas")).to_be_visible()
    assert tab.errors == []


def test_character_moves_and_a_screenshot_is_kept(context, graph_url, info):
    """Walking, the figure on screen travels and swings its limbs, and the pose drawn is the one
    the server streamed (its forward kinematics against the downloaded frames')."""
    tab = Tab(context, graph_url)
    root = root_layer(info)["name"]
    tab.toggle_pause(True)
    tab.click_clip(root, "walk_normal")
    tab.page.locator("#speed").fill("4")  # the speed slider: the walk comes on four times sooner
    tab.toggle_pause(False)
    tab.wait_until_playing(root, "walk_normal")
    frame, before = tab.shown()
    tab.wait_for_frame(frame + 10)
    _, after = tab.shown()
    tab.toggle_pause(True)
    pelvis = info["skeleton"]["pelvis"]
    travel = np.linalg.norm((after - before)[pelvis, [0, 2]])
    assert travel > 20.0, f"the pelvis moved {travel:.1f} cm in 10 frames of walking"
    swing = np.linalg.norm((after - after[pelvis]) - (before - before[pelvis]), axis=1).max()
    assert swing > 5.0, f"no joint moved more than {swing:.1f} cm relative to the pelvis"
    clip = played(tab)
    tab.wait_for_frame(clip.n_frames)
    frame, joints = tab.shown()
    assert frame == clip.n_frames
    np.testing.assert_allclose(joints, clip.positions()[-1], atol=0.01)
    ARTIFACTS.mkdir(exist_ok=True)
    tab.page.screenshot(path=str(ARTIFACTS / "viewer.png"))
    assert tab.errors == []


def test_clicking_a_clip_plays_it_and_children_follow_rule_1(context, graph_url, info):
    """A click on a root clip is acknowledged in its row at once and the layer arrives at the
    clip; a child's click is taken or refused by rule 1, as the parent's clip on screen says."""
    tab = Tab(context, graph_url)
    root = root_layer(info)
    target = other_clip(root, tab.status(root["name"]))
    tab.click_clip(root["name"], target)
    expect(tab.layer(root["name"]).locator(".note")).to_have_text(f"{root['name']}: {target} requested", timeout=20_000)
    tab.wait_until_playing(root["name"], target)
    tab.toggle_pause(True)  # from here nothing moves: each outcome follows from what is shown
    names = [layer["name"] for layer in info["layers"]]
    for layer in info["layers"]:
        if layer["parent"] < 0:
            continue
        parent = names[layer["parent"]]
        parent_clip = shown_clip(tab.status(parent))
        clip = layer["clips"][0]["name"]
        tab.click_clip(layer["name"], clip)
        row = tab.layer(layer["name"])
        if parent_clip in {c["name"] for c in layer["clips"]}:
            expected = f"{layer['name']}: {clip} requested"
            expect(row.locator(".status")).to_contain_text(f"→ {clip} pending", timeout=20_000)
        else:
            why = f"rule 1: the {parent} motion '{parent_clip}' is not in the {layer['name']} graph"
            expected = f"{layer['name']}: {why}"
        expect(row.locator(".note")).to_have_text(expected, timeout=20_000)
    assert tab.errors == []


def test_bad_script_shows_its_error_inline(context, graph_url, info):
    tab = Tab(context, graph_url)
    tab.toggle_pause(True)  # the messages are what is tested, not the motion
    error = tab.page.locator("#script-error")
    tab.page.fill("#script-input", "walk with with")
    tab.page.click("#script-run")
    expect(error).to_be_visible(timeout=20_000)
    expect(error).to_contain_text("column 11: expected a motion name or tag after 'with'")
    expect(error).to_contain_text("^")
    clip = root_layer(info)["clips"][0]["name"]
    tab.page.fill("#script-input", clip + "zz")
    tab.page.press("#script-input", "Enter")
    expect(error).to_contain_text("did you mean", timeout=20_000)
    expect(error).to_contain_text(clip)
    tab.page.fill("#script-input", clip)
    tab.page.press("#script-input", "Enter")
    expect(tab.page.locator("#script-result")).to_contain_text(clip, timeout=20_000)
    expect(error).to_be_hidden()
    assert tab.errors == []


def test_pause_step_and_download(context, graph_url, info):
    tab = Tab(context, graph_url)
    tab.toggle_pause(True)  # the space key pauses; the button below plays again
    expect(tab.page.locator("#pause")).to_have_text("Play", timeout=20_000)
    frame, _ = tab.shown()
    before = tab.clock()
    tab.page.click("#step")
    tab.wait_for_frame(frame + 1)
    # the next frame the server sent is the stepped one: nothing played while paused
    assert tab.shown()[0] == frame + 1
    assert tab.clock() == pytest.approx(before + 1 / info["fps"], abs=0.011)
    clip = played(tab)
    assert clip.n_frames == frame + 1  # the download holds every frame this tab was sent
    tab.page.click("#pause")
    expect(tab.page.locator("#pause")).to_have_text("Pause", timeout=20_000)
    tab.wait_for_frame(frame + 2)  # playing again
    assert tab.errors == []


def test_a_second_tab_has_its_own_state(context, graph_url, info):
    first, second = Tab(context, graph_url, wait=False), Tab(context, graph_url, wait=False)
    first.wait_live()  # both pages start their WebGL at once
    second.wait_live()
    assert first.page.locator("#download").get_attribute("href") != second.page.locator(
        "#download"
    ).get_attribute("href")
    first.toggle_pause(True)
    root = root_layer(info)
    target = other_clip(root, first.status(root["name"]))
    first.click_clip(root["name"], target)
    expect(first.layer(root["name"]).locator(".status")).to_contain_text(f"→ {target}", timeout=20_000)
    t0 = second.clock()
    second.page.wait_for_function(f"() => parseFloat(document.querySelector('#clock').textContent) > {t0}")
    assert "paused" not in second.page.locator("#clock").inner_text()
    assert "pending" not in second.status(root["name"])
    assert first.errors == [] and second.errors == []


def test_view_plays_a_bvh_file_in_the_same_page(context, bvh_url):
    """The figure on screen is the file's pose at the frame shown, by the page's own FK, and moves."""
    tab = Tab(context, bvh_url)
    expect(tab.page.locator("#model-name")).to_have_text(f"BVH file {WALK_BVH.stem}")
    expect(tab.page.locator(".layer")).to_have_count(1)
    expect(tab.layer("Clip").locator("button.clip")).to_have_text(WALK_BVH.stem)
    expect(tab.page.locator("#script")).to_be_hidden()
    positions = mlmg.load_bvh(WALK_BVH).positions()
    first, at_first = tab.shown()
    tab.wait_for_frame(first + 10)
    later, at_later = tab.shown()
    for frame, joints in ((first, at_first), (later, at_later)):  # the n-th frame sent is file frame n - 1
        np.testing.assert_allclose(joints, positions[(frame - 1) % len(positions)], atol=0.01, err_msg=str(frame))
    assert np.linalg.norm(at_later - at_first, axis=1).max() > 5.0
    tab.toggle_pause(True)
    ARTIFACTS.mkdir(exist_ok=True)
    tab.page.screenshot(path=str(ARTIFACTS / "viewer-bvh.png"))
    assert tab.errors == []
