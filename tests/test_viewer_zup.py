"""The viewer on libraries other than the sample, in the real browser of test_viewer_browser: on a
Z-up library the figure stands up, plays and answers a clip button exactly as on the Y-up build of
the same clips, `view` of a Z-up file shows the file's motion standing up, and a game engine's rig
shows its figure without the helper joints beside it.

mlmg turns Z-up files Y-up on reading and the page works Y-up, so a Z-up graph's page must show,
frame for frame, what the Y-up graph's page shows. Two tabs, one per build, are paused at the same
frame count and compared; they are then stepped by the same frames in one step message each, on
the page's own websocket (kept by an init script: the step button asks for one frame at a time).
"""

from __future__ import annotations

import io
import shutil
from collections.abc import Iterator
from pathlib import Path

import httpx2 as httpx
import matplotlib.image
import numpy as np
import pytest
from conftest import SAMPLES
from test_viewer_browser import (  # noqa: F401 - browser and context are fixtures (browser waits for `servers`)
    ARTIFACTS,
    Server,
    Tab,
    browser,
    context,
    expect,
    played,
    pytestmark,
    root_layer,
)

from mlmg.apps.server.app import clip_info
from mlmg.construct.layers import build_multilayer
from mlmg.graph.store import save_graph
from mlmg.motion.axes import detect_up, to_y_up, written_up
from mlmg.motion.bvh import load_bvh, save_bvh
from mlmg.project import load_project
from mlmg.project.init import write_default_config
from mlmg.testing.game_rig import game_rig

CLIP_FILES = [SAMPLES / f"dataset-1_{name}_001.bvh" for name in ("walk_normal", "run_proud", "bow_normal")]
RUN = "run_proud_001"
# An init script: the page's websocket kept where the test can send on it, and a count of the step
# replies whose status line the page has taken in (the status comes right after the reply; this
# listener, added first, runs before the page's own, which has then taken it in too).
TEST_SOCKET = """{
  const Native = window.WebSocket;
  window.testSteps = 0;
  window.WebSocket = class extends Native {
    constructor(...args) {
      super(...args);
      window.testSocket = this;
      let stepped = false;
      this.addEventListener("message", (event) => {
        if (typeof event.data !== "string") return;
        const message = JSON.parse(event.data);
        if (message.type === "reply" && message.re === "step") stepped = true;
        else if (message.type === "status" && stepped) { stepped = false; window.testSteps += 1; }
      });
    }
  };
}"""
LIT = 0.6  # every channel of the figure's lit bones and joints (root-layer grey) is brighter; nothing else's is


@pytest.fixture(scope="module")
def libraries(tmp_path_factory) -> dict[str, Path]:
    """The clips as their Y-up files and as Z-up files, each library made into a graph as a user
    would (`mlmg init`'s config, then the build); and the Z-up walk file, for `view`."""
    root = tmp_path_factory.mktemp("zup")
    paths = {}
    for up in ("y", "z"):
        folder = root / up / "lib"  # one library name for both: the page shows it
        folder.mkdir(parents=True)
        for file in CLIP_FILES:
            if up == "y":
                shutil.copy(file, folder / file.name)
            else:
                save_bvh(written_up(load_bvh(file), "z"), folder / file.name)
        [(config, settings, _)] = write_default_config(folder, root / up / "lib.toml")
        assert settings["up"] == up
        paths[up] = root / up / "lib.mlmg"
        save_graph(build_multilayer(load_project(config)), paths[up])
    paths["walk"] = root / "z" / "lib" / CLIP_FILES[0].name
    rig = root / "rig" / "lib"
    rig.mkdir(parents=True)
    for file in CLIP_FILES:
        save_bvh(game_rig(load_bvh(file)), rig / file.name)
    [(config, _, _)] = write_default_config(rig, root / "rig" / "lib.toml")
    paths["rig"] = root / "rig" / "lib.mlmg"
    save_graph(build_multilayer(load_project(config)), paths["rig"])
    return paths


@pytest.fixture(scope="module")
def servers(libraries) -> Iterator[dict[str, Server]]:
    """`serve` of each build and `view` of the Z-up walk file, started together."""
    started = {
        "z": Server("serve", libraries["z"]),
        "y": Server("serve", libraries["y"]),
        "view": Server("view", libraries["walk"]),
        "rig": Server("serve", libraries["rig"]),
    }
    yield started
    for server in started.values():
        server.stop()


@pytest.fixture()
def pages(request):
    """test_viewer_browser's browser context, its pages keeping their websocket where the test
    can send on it."""
    shared = request.getfixturevalue("context")
    shared.add_init_script(TEST_SOCKET)
    return shared


def settled(tab: Tab) -> tuple[int, np.ndarray]:
    """``tab.shown()`` once the page has drawn the newest pose it has (it draws on its next
    animation frame: a pause's reply comes before the last frames are drawn)."""
    tab.page.evaluate("() => new Promise(done => requestAnimationFrame(() => requestAnimationFrame(done)))")
    return tab.shown()


def step(tab: Tab, frames: int) -> tuple[int, np.ndarray]:
    """A paused page stepped on by ``frames`` frames, in one step message; the pose then shown,
    once the page has the status line that came with the step's reply."""
    before = tab.page.evaluate("() => testSteps")
    tab.page.evaluate("n => testSocket.send(JSON.stringify({type: 'step', frames: n}))", frames)
    tab.page.wait_for_function(f"() => testSteps > {before}", timeout=90_000)
    return settled(tab)


def paused_together(first: Tab, second: Tab) -> tuple[int, np.ndarray, np.ndarray]:
    """Both tabs paused and the one behind stepped up to the other: the frame count and both poses."""
    first.toggle_pause(True)
    second.toggle_pause(True)
    (a, at_first), (b, at_second) = settled(first), settled(second)
    if a < b:
        a, at_first = step(first, b - a)
    elif b < a:
        b, at_second = step(second, a - b)
    assert a == b
    return a, at_first, at_second


def assert_standing(info: dict, joints: np.ndarray) -> None:
    """The pose stands on the floor in the page's world (Y up): of the joints drawn (not the root's
    chain above the pelvis) the head is the highest and a foot or toe the lowest, that one just
    above the library's floor (Y = 0), and the figure is far taller than it is wide."""
    sk = info["skeleton"]
    names, parents = sk["names"], sk["parents"]
    above, p = set(), parents[sk["pelvis"]]
    while p >= 0:
        above.add(p)
        p = parents[p]
    drawn = [j for j in range(len(names)) if j not in above]
    y = joints[drawn, 1]
    highest, lowest = names[drawn[int(y.argmax())]], names[drawn[int(y.argmin())]]
    assert highest == "Head", f"the highest joint drawn is {highest}"
    assert "Foot" in lowest or "Toes" in lowest, f"the lowest joint drawn is {lowest}"
    height = y.max() - y.min()
    width = np.ptp(joints[drawn][:, [0, 2]], axis=0).max()
    assert 0.0 < y.min() < 0.1 * height, f"the lowest joint is {y.min():.1f} cm above the floor"
    assert height > 1.5 * width, f"the figure is {height:.1f} cm tall and {width:.1f} cm wide"


def assert_same_figure(shown: dict, expected: dict) -> None:
    """Two skeletons as /api/info describes them are one figure (the page draws from this)."""
    for key in ("names", "parents", "pelvis"):
        assert shown[key] == expected[key], key
    np.testing.assert_allclose(shown["offsets"], expected["offsets"], atol=1e-4)
    for at, sites in zip(shown["end_sites"], expected["end_sites"], strict=True):
        np.testing.assert_allclose(np.reshape(at, (-1, 3)), np.reshape(sites, (-1, 3)), atol=1e-4)


def figure_on_screen(tab: Tab) -> tuple[int, int, int, int]:
    """The box (left, top, right, bottom) of the figure's pixels in the 3D view (the clock and
    legend over it masked): its bones and joints are the only things drawn this bright."""
    view = tab.page.locator("#view canvas")
    shot = view.screenshot(mask=[tab.page.locator("#clock"), tab.page.locator("#legend")])
    rgb = matplotlib.image.imread(io.BytesIO(shot), format="png")[..., :3]
    rows, cols = np.nonzero(rgb.min(axis=2) > LIT)
    assert rows.size, "no figure on screen"
    return int(cols.min()), int(rows.min()), int(cols.max()), int(rows.max())


def assert_framed_upright(tab: Tab) -> None:
    """The figure is on screen, well inside the view, and taller than wide there too."""
    left, top, right, bottom = box = figure_on_screen(tab)
    width, height = tab.page.locator("#view canvas").evaluate("c => [c.clientWidth, c.clientHeight]")
    assert 0 < left < right < width - 1 and 0 < top < bottom < height - 1, (box, width, height)
    assert bottom - top > 1.5 * (right - left), f"the figure's box on screen is {box}"


def test_a_z_up_graph_shows_and_plays_what_its_y_up_build_does(pages, servers):
    infos = {up: httpx.get(servers[up].url + "api/info").json() for up in ("z", "y")}
    assert_same_figure(infos["z"]["skeleton"], infos["y"]["skeleton"])
    root = root_layer(infos["z"])["name"]
    tabs = {up: Tab(pages, servers[up].url, wait=False) for up in ("z", "y")}
    for tab in tabs.values():
        tab.wait_live()
    z, y = tabs["z"], tabs["y"]
    frame, at_z, at_y = paused_together(z, y)
    np.testing.assert_allclose(at_z, at_y, atol=1e-3, err_msg=f"frame {frame}")
    assert z.status(root) == y.status(root)
    assert_standing(infos["z"], at_z)
    assert_framed_upright(z)

    for tab in tabs.values():  # the same clip asked for at the same frame in both
        tab.click_clip(root, RUN)
        expect(tab.layer(root).locator(".note")).to_have_text(f"{root}: {RUN} requested", timeout=20_000)
    stepped = 0
    while not (status := z.status(root)).startswith(f"play · {RUN} ·") or "pending" in status or "blending" in status:
        assert stepped < 300, f"{RUN} not reached in {stepped} frames: {status}"
        frame, at_z = step(z, 15)
        stepped += 15
    frame_y, at_y = step(y, stepped)
    assert frame_y == frame
    assert y.status(root) == status
    np.testing.assert_allclose(at_z, at_y, atol=1e-3, err_msg=f"frame {frame}")
    assert_standing(infos["z"], at_z)
    assert_framed_upright(z)
    ARTIFACTS.mkdir(exist_ok=True)
    z.page.screenshot(path=str(ARTIFACTS / "viewer-zup.png"))

    # what the page offers to download is Z-up, as the library's files are, and is what was shown
    clip = played(z)
    assert clip.n_frames == frame and detect_up([clip]) == "z"
    np.testing.assert_allclose(to_y_up(clip, "z").positions()[-1], at_z, atol=0.01)
    assert z.errors == [] and y.errors == []


def test_view_shows_a_z_up_file_standing_as_its_y_up_original(pages, servers):
    info = httpx.get(servers["view"].url + "api/info").json()
    original = load_bvh(CLIP_FILES[0])
    assert_same_figure(info["skeleton"], clip_info(original)["skeleton"])
    tab = Tab(pages, servers["view"].url)
    expect(tab.page.locator("#model-name")).to_have_text(f"BVH file {CLIP_FILES[0].stem}")
    positions = original.positions()
    first, at_first = settled(tab)
    tab.wait_for_frame(first + 10)
    later, at_later = settled(tab)
    assert np.linalg.norm(at_later - at_first, axis=1).max() > 5.0  # it plays
    tab.toggle_pause(True)
    frame, joints = settled(tab)
    for shown, at in ((first, at_first), (later, at_later), (frame, joints)):  # the n-th frame sent is file frame n - 1
        np.testing.assert_allclose(at, positions[(shown - 1) % len(positions)], atol=0.01, err_msg=str(shown))
    assert_standing(info, joints)
    assert_framed_upright(tab)
    assert tab.errors == []


def test_a_game_rigs_helpers_are_not_drawn_and_its_figure_stays_framed(pages, servers):
    """A game rig's IK helpers hang from the root at the origin: drawn, they were bones from the
    origin to each foot and hand, and the camera framed the origin with the figure. The page draws
    the pelvis' subtree only (api/info's ``hidden``, the page's mlmgViewer.drawn()), and the figure
    stays upright in view as it walks away from the origin."""
    info = httpx.get(servers["rig"].url + "api/info").json()
    sk = info["skeleton"]
    hidden = sorted(sk["names"][j] for j in sk["hidden"])
    assert hidden == ["ik_foot_l", "ik_foot_r", "ik_foot_root", "ik_hand_gun", "ik_hand_l", "ik_hand_r",
                      "ik_hand_root", "root"]  # fmt: skip
    tab = Tab(pages, servers["rig"].url)
    drawn = sorted(sk["names"][j] for j in tab.page.evaluate("() => mlmgViewer.drawn()"))
    assert len(drawn) == len(sk["names"]) - len(hidden) and not set(drawn) & set(hidden)
    pelvis, away = sk["pelvis"], 0.0
    for _ in range(40):  # the session plays on from where it starts: until the figure is well off the origin
        frame, joints = settled(tab)
        away = float(np.linalg.norm(joints[pelvis, [0, 2]]))
        if away > 50.0:
            break
        tab.wait_for_frame(frame + 15)
    assert away > 50.0, f"the pelvis is {away:.1f} from the origin, where the helpers' roots stay"
    tab.toggle_pause(True)
    assert_framed_upright(tab)
    assert tab.errors == []
