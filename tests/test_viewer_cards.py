"""The viewer's layer cards and script box say only what is current (Chromium, as in
test_viewer_browser, whose servers, browser and tabs these tests share)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from test_viewer_browser import (  # noqa: F401 - browser, context and graph_url are fixtures (browser waits for `servers`)
    Server,
    Tab,
    browser,
    context,
    expect,
    graph_url,
    pytestmark,
)


@pytest.fixture(scope="module")
def servers(sample_graph_path) -> Iterator[dict[str, Server]]:
    started = {"serve": Server("serve", sample_graph_path)}
    yield started
    started["serve"].stop()


def test_a_cards_answer_goes_when_a_script_asks_that_layer_something_else(context, graph_url):  # noqa: F811 - fixtures
    """RUN on Full-Body, POINT on Left-Arm, then the script `WALK with Upper-Body WAVE`: the cards no
    longer say "run_happy, run_proud, run_tired requested" (or POINT's) while the body walks, and
    the script's long explanation, shown unwrapped in a box of bounded height, leaves the "Motion
    Script" heading and the cards in view."""
    tab = Tab(context, graph_url)
    tab.toggle_pause(True)  # paused: each outcome follows from the messages, not from the motion
    body, arm = tab.layer("Full-Body"), tab.layer("Left-Arm")
    body.locator("button.tag[data-tag='RUN']").click()
    expect(body.locator(".note")).to_have_text("Full-Body: run_happy, run_proud, run_tired requested", timeout=20_000)
    arm.locator("button.tag[data-tag='POINT']").click()
    expect(arm.locator(".note")).not_to_be_empty(timeout=20_000)
    tab.page.fill("#script-input", "WALK with Upper-Body WAVE")
    tab.page.press("#script-input", "Enter")
    result = tab.page.locator("#script-result")
    expect(result).to_contain_text("WAVE -> Upper-Body", timeout=20_000)
    expect(body.locator(".status")).to_contain_text("→ walk_", timeout=20_000)
    expect(body.locator(".note")).to_be_hidden()
    expect(arm.locator(".note")).to_be_hidden()
    assert "requested" not in tab.page.locator("#layers").inner_text()

    box = result.bounding_box()
    lines = result.inner_text().count("\n") + 1
    line_height = result.evaluate("e => parseFloat(getComputedStyle(e).lineHeight)")
    assert result.evaluate("e => e.scrollWidth > e.clientWidth")  # its long lines are not wrapped ...
    assert lines * line_height > box["height"] and box["height"] <= 10 * line_height  # ... nor all shown at once
    tab.page.locator("#panel").evaluate("p => { p.scrollTop = p.scrollHeight; }")
    heading = tab.page.locator("label[for='script-input']").bounding_box()
    panel = tab.page.locator("#panel").bounding_box()
    assert panel["y"] <= heading["y"] and heading["y"] + heading["height"] <= panel["y"] + panel["height"]
    centre = (heading["x"] + heading["width"] / 2, heading["y"] + heading["height"] / 2)
    on_top = tab.page.evaluate("([x, y]) => document.elementFromPoint(x, y)?.getAttribute('for')", list(centre))
    assert on_top == "script-input"
    assert tab.errors == []
