"""The viewer in a real browser: Debian's headless Chromium driven by Playwright, against
`serve` and `view` running as real servers (uvicorn, in a subprocess) on the sample graph."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from conftest import REPO, SAMPLES

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]
ARTIFACTS = REPO / "test-artifacts"
WALK_BVH = SAMPLES / "dataset-1_walk_normal_001.bvh"

pytestmark = [
    pytest.mark.browser,
    # CI sets MLMG_REQUIRE_BROWSER, so there a missing Chromium fails instead of skipping
    pytest.mark.skipif(
        not CHROMIUM.exists() and not os.environ.get("MLMG_REQUIRE_BROWSER"),
        reason="needs Chromium at /usr/bin/chromium (apt-get install chromium)",
    ),
]
sync_api = pytest.importorskip("playwright.sync_api", reason="needs the playwright package (pip install playwright)")
expect = sync_api.expect


def start_server(command: str, path: Path) -> Iterator[str]:
    """Run ``mlmg.apps.server.commands.<command>(path, port=0)`` and yield the address it prints."""
    code = f"import sys; from mlmg.apps.server.commands import {command}; {command}(sys.argv[1], port=0)"
    proc = subprocess.Popen([sys.executable, "-c", code, str(path)], stdout=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert "http://127.0.0.1:" in line, f"the server did not start: {line!r}"
        yield line.split(": ", 1)[1].split()[0]
    finally:
        proc.terminate()
        proc.wait(timeout=10)


@pytest.fixture(scope="module")
def graph_url(sample_graph_path) -> Iterator[str]:
    yield from start_server("serve", sample_graph_path)


@pytest.fixture(scope="module")
def bvh_url() -> Iterator[str]:
    yield from start_server("view", WALK_BVH)


@pytest.fixture(scope="module")
def browser():
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        yield b
        b.close()


class Tab:
    """A page with every console error and uncaught exception collected."""

    def __init__(self, context, url: str):
        self.errors: list[str] = []
        self.page = context.new_page()
        self.page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.goto(url)
        expect(self.page.locator("#conn")).to_have_text("live", timeout=10_000)
        expect(self.page.locator("#download")).not_to_have_class(re.compile(r"\bdisabled\b"), timeout=10_000)

    def layer(self, name: str):
        return self.page.locator(f".layer[data-layer='{name}']")

    def status(self, name: str) -> str:
        return self.layer(name).locator(".status").inner_text()

    def clock(self) -> float:
        return float(self.page.locator("#clock").inner_text().split()[0])


@pytest.fixture()
def context(browser):
    ctx = browser.new_context(viewport={"width": 1400, "height": 860})
    yield ctx
    ctx.close()


@pytest.fixture()
def info(graph_url) -> dict:
    return httpx.get(graph_url + "api/info").json()


def root_layer(info: dict) -> dict:
    return next(layer for layer in info["layers"] if layer["parent"] < 0)


def other_clip(layer: dict, status: str) -> str:
    """A clip of the layer that is not the one its status line shows."""
    current = status.split(" · ")[1]
    return next(c["name"] for c in layer["clips"] if c["name"] != current)


def test_page_loads_with_every_layer_and_no_console_errors(context, graph_url, info):
    tab = Tab(context, graph_url)
    for layer in info["layers"]:
        row = tab.layer(layer["name"])
        expect(row.locator(".status")).to_contain_text("frame")
        buttons = row.locator("button.clip")
        expect(buttons).to_have_count(len(layer["clips"]))
        assert buttons.evaluate_all("bs => bs.map(b => b.dataset.clip)") == [c["name"] for c in layer["clips"]]
        tags = {t for c in layer["clips"] for t in c["tags"]}
        expect(row.locator("button.tag")).to_have_count(len(tags))
    expect(tab.page.locator("canvas")).to_be_visible()
    tab.page.wait_for_timeout(1000)
    assert tab.errors == []


def test_character_moves_and_a_screenshot_is_kept(context, graph_url):
    tab = Tab(context, graph_url)
    view = tab.page.locator("#view")
    tab.page.wait_for_timeout(500)
    first = view.screenshot()
    tab.page.wait_for_timeout(1000)
    second = view.screenshot()
    assert first != second
    ARTIFACTS.mkdir(exist_ok=True)
    tab.page.screenshot(path=str(ARTIFACTS / "viewer.png"))
    assert tab.errors == []


def test_clicking_a_clip_changes_its_layer_status_within_3_s(context, graph_url, info):
    tab = Tab(context, graph_url)
    root = root_layer(info)
    target = other_clip(root, tab.status(root["name"]))
    tab.layer(root["name"]).locator(f"button.clip[data-clip='{target}']").click()
    expect(tab.layer(root["name"]).locator(".status")).to_contain_text(target, timeout=3000)
    expect(tab.layer(root["name"]).locator(".note")).to_have_text(f"{root['name']}: {target} requested")
    for layer in info["layers"]:
        if layer["parent"] < 0:
            continue
        # a child layer either shows the clip or says why not (rule 1), in its own row
        row = tab.layer(layer["name"])
        clip = layer["clips"][0]["name"]
        row.locator(f"button.clip[data-clip='{clip}']").click()
        tab.page.wait_for_function(
            """([row, clip]) => {
                 const el = document.querySelector(`.layer[data-layer='${row}']`);
                 return el.querySelector('.status').textContent.includes(clip)
                     || el.querySelector('.note').textContent.length > 0;
               }""",
            arg=[layer["name"], clip],
            timeout=3000,
        )
    assert tab.errors == []


def test_bad_script_shows_its_error_inline(context, graph_url, info):
    tab = Tab(context, graph_url)
    error = tab.page.locator("#script-error")
    tab.page.fill("#script-input", "walk with with")
    tab.page.click("#script-run")
    expect(error).to_be_visible(timeout=3000)
    expect(error).to_contain_text("column 11: expected a motion name or tag after 'with'")
    expect(error).to_contain_text("^")
    clip = root_layer(info)["clips"][0]["name"]
    tab.page.fill("#script-input", clip + "zz")
    tab.page.press("#script-input", "Enter")
    expect(error).to_contain_text("did you mean", timeout=3000)
    expect(error).to_contain_text(clip)
    tab.page.fill("#script-input", clip)
    tab.page.press("#script-input", "Enter")
    expect(tab.page.locator("#script-result")).to_contain_text(clip, timeout=3000)
    expect(error).to_be_hidden()
    assert tab.errors == []


def test_pause_step_and_download(context, graph_url, info):
    tab = Tab(context, graph_url)
    tab.page.click("#pause")
    expect(tab.page.locator("#pause")).to_have_text("Play", timeout=3000)
    expect(tab.page.locator("#clock")).to_contain_text("paused")
    before = tab.clock()
    tab.page.wait_for_timeout(500)
    assert tab.clock() == before
    tab.page.click("#step")
    tab.page.wait_for_function(f"() => parseFloat(document.querySelector('#clock').textContent) > {before}")
    assert tab.clock() == pytest.approx(before + 1 / info["fps"], abs=0.011)
    response = tab.page.request.get(tab.page.locator("#download").evaluate("a => a.href"))
    assert response.ok and response.text().startswith("HIERARCHY")
    tab.page.click("#pause")
    expect(tab.page.locator("#pause")).to_have_text("Pause", timeout=3000)
    assert tab.errors == []


def test_a_second_tab_has_its_own_state(context, graph_url, info):
    first, second = Tab(context, graph_url), Tab(context, graph_url)
    assert first.page.locator("#download").get_attribute("href") != second.page.locator(
        "#download"
    ).get_attribute("href")
    first.page.click("#pause")
    expect(first.page.locator("#clock")).to_contain_text("paused", timeout=3000)
    root = root_layer(info)
    target = other_clip(root, first.status(root["name"]))
    first.layer(root["name"]).locator(f"button.clip[data-clip='{target}']").click()
    expect(first.layer(root["name"]).locator(".status")).to_contain_text(f"→ {target}", timeout=3000)
    t0 = second.clock()
    time.sleep(0.5)
    assert second.clock() > t0
    assert "paused" not in second.page.locator("#clock").inner_text()
    assert "pending" not in second.status(root["name"])
    assert first.errors == [] and second.errors == []


def test_view_plays_a_bvh_file_in_the_same_page(context, bvh_url):
    tab = Tab(context, bvh_url)
    expect(tab.page.locator("#model-name")).to_have_text(f"BVH file {WALK_BVH.stem}")
    expect(tab.page.locator(".layer")).to_have_count(1)
    expect(tab.layer("Clip").locator("button.clip")).to_have_text(WALK_BVH.stem)
    expect(tab.page.locator("#script")).to_be_hidden()
    view = tab.page.locator("#view")
    first = view.screenshot()
    tab.page.wait_for_timeout(1000)
    assert view.screenshot() != first
    ARTIFACTS.mkdir(exist_ok=True)
    tab.page.screenshot(path=str(ARTIFACTS / "viewer-bvh.png"))
    assert tab.errors == []
