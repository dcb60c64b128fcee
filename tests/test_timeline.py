"""The timeline of a run: lanes made from the event log alone are what each layer showed, frame
for frame; `mlmg plot timeline` draws those lanes, with its labels inside their room."""

from __future__ import annotations

import json

import matplotlib.image as mpimg
import pytest
from matplotlib.patches import Rectangle
from matplotlib.text import Text

from mlmg.apps.synthesis import run_script, write_run
from mlmg.apps.timeline import Timeline, read_timeline, timeline
from mlmg.apps.viz.timeline import plot_timeline
from mlmg.project.sample import sample_script
from mlmg.runtime.controller import Controller, Settings
from mlmg.script.parser import parse_script
from mlmg.script.runner import ScriptRunner

pytestmark = pytest.mark.long
DEMO = sample_script().read_text(encoding="utf-8")
# a minute of many clips: every layer changes often, commands a few seconds apart
BUSY = "\n".join(
    [
        "walk_happy for 3 sec", "WALK with Upper-Body TALK for 3 sec", "run_proud for 2 sec", "IDLE for 2 sec",
        "bow_happy for 2 sec", "WALK with Upper-Body WAVE with Left-Arm CALL for 4 sec", "guide_tired for 3 sec",
        "TALK and IDLE for 3 sec", "walk_tired with Right-Arm BYEBYE for 4 sec", "respond_normal for 2 sec",
        "RUN for 3 sec", "WALK with Upper-Body bye_happy for 3 sec", "byebye_normal for 3 sec", "WALK for 3 sec",
    ]
)


def _layers(graph) -> list[tuple[str, int]]:  # noqa: ANN001 - a MultiLayerGraph
    return [(lg.name, lg.parent) for lg in graph.layers]


@pytest.mark.parametrize(
    ("settings", "kinds"),
    [
        (None, {"take-over", "transition", "sync-blend", "forced-blend", "release"}),
        (Settings(fade_in_seconds=0.1, return_seconds=0.2), {"take-over", "fade-in", "forced-blend", "release"}),
    ],
)
def test_lanes_made_from_the_event_log_are_what_each_layer_showed(sample_graph, settings, kinds):
    """Every frame, each lane's segment is the clip the controller says the layer shows
    (Controller.effective) and whether it plays it itself (active): the events alone hold it."""
    g = sample_graph
    controller = Controller(g, seed=0, settings=settings)
    runner = ScriptRunner(controller)
    runner.enqueue(runner.resolve_script(parse_script(DEMO)))
    shown, layers = [], range(len(g.layers))
    frames = int(40 * g.fps)
    for _ in range(frames):
        runner.step()
        shown.append([(g.clip_names[controller.effective(li)[0]], controller.active(li)) for li in layers])
    events = [e.as_dict() for e in controller.events]
    assert kinds <= {e["event"] for e in events}  # the rules the lanes follow are all exercised
    tl = timeline(_layers(g), events, frames / g.fps)
    assert [lane.name for lane in tl.lanes] == ["Full-Body", "Upper-Body", "Left-Arm", "Right-Arm"]
    wrong = []
    for lane in tl.lanes:
        li = g.layer_index(lane.name)
        for i in range(frames):
            t = (i + 0.5) / g.fps  # frame i shows from i / fps
            at = [(s.clip, s.own) for s in lane.segments if s.start <= t < s.end]
            if at != [shown[i][li]]:
                wrong.append(f"{lane.name} frame {i}: lane {at}, shown {shown[i][li]}")
    assert not wrong, "\n".join(wrong[:10])
    assert [f.text for f in tl.commands] == [line for line in DEMO.splitlines() if line and not line.startswith("#")]


def _bars(fig) -> dict[str, list[tuple[float, float, str, bool]]]:  # noqa: ANN001 - a Figure
    """The segments drawn, by lane name: (start, end, clip, own) from the bars' rectangles."""
    ax = fig.axes[0]
    names = [t.get_text() for t in ax.get_yticklabels()]
    rows = {round(y): name for y, name in zip(ax.get_yticks(), names, strict=True)}
    out: dict[str, list] = {name: [] for name in names}
    for p in ax.patches:
        if isinstance(p, Rectangle) and p.get_gid() == "segment":
            row = rows[round(p.get_y() + p.get_height() / 2)]
            out[row].append((p.get_x(), p.get_x() + p.get_width(), p.get_label(), p.get_alpha() == 1.0))
    return {name: sorted(bars) for name, bars in out.items()}


def test_plot_timeline_draws_the_lanes_of_the_event_log(sample_graph, tmp_path, drawn):
    """`mlmg run`'s events file plotted: each lane's bars tile the run, every transition to
    another clip starts a bar of that clip at its blend's end, every release starts a bar of the
    parent's motion, every take-over one of its own, and the PNG is written."""
    g = sample_graph
    result = run_script(g, parse_script(DEMO), seed=0)
    events_path = write_run(result, tmp_path / "demo.bvh")
    out = plot_timeline(read_timeline(events_path), tmp_path / "t.png", title=events_path.name)
    assert mpimg.imread(out).shape[1] >= 1500
    bars = _bars(drawn[-1])
    seconds = result.clip.n_frames / g.fps
    for name, lane in bars.items():
        assert lane[0][0] == 0 and lane[-1][1] == pytest.approx(seconds), name
        tiled = all(a[1] == pytest.approx(b[0]) for a, b in zip(lane, lane[1:], strict=False))
        assert tiled, f"{name}: a gap or an overlap"
    events = json.loads(events_path.read_text())["events"]
    checked = 0
    for e in events:
        lane = bars[e["layer"]]
        if e["event"] == "transition" and e["to"] != e["clip"]:
            start = e["time"] + e["blend"]
            assert any(b[0] == pytest.approx(start) and b[2] == e["to"] for b in lane), e
            checked += 1
        elif e["event"] in ("release", "take-over"):  # the parent's motion, or its own from the same clip
            assert any(b[0] == pytest.approx(e["time"]) and b[3] == (e["event"] == "take-over") for b in lane), e
            checked += 1
    assert checked > 15


def test_a_minute_of_many_clips_keeps_every_label_in_its_room(sample_graph, tmp_path, drawn):
    """60 s of 14 commands: each bar's label fits inside its bar (elided when long, left out when
    no room), command labels of a row never overlap, and the title fits the figure."""
    g = sample_graph
    result = run_script(g, parse_script(BUSY), seconds=60.0, seed=1)
    tl = timeline(_layers(g), result.events, 60.0)
    assert len({s.clip for lane in tl.lanes for s in lane.segments}) >= 10
    plot_timeline(tl, tmp_path / "busy.png", title="busy " * 60)
    fig = drawn[-1]
    renderer = fig.canvas.get_renderer()
    lanes_ax, flags_ax = fig.axes[:2]
    bars = [p.get_window_extent(renderer) for p in lanes_ax.patches if p.get_gid() == "segment"]
    labels = [t for t in lanes_ax.texts if isinstance(t, Text)]
    elided = [t for t in labels if t.get_text().endswith("…")]
    assert labels and elided
    for t in labels:
        box = t.get_window_extent(renderer)
        inside = [b for b in bars if b.x0 <= box.x0 and box.x1 <= b.x1 and b.y0 <= box.y0 and box.y1 <= b.y1]
        assert inside, f"label {t.get_text()!r} sticks out of its bar"
    by_row: dict[float, list] = {}
    for t in flags_ax.texts:
        by_row.setdefault(t.get_position()[1], []).append(t.get_window_extent(renderer))
    for boxes in by_row.values():
        assert all(a.x1 <= b.x0 for a, b in zip(boxes, boxes[1:], strict=False)), "command labels overlap"
    title = fig._suptitle.get_window_extent(renderer)
    assert title.x0 >= 0 and title.x1 <= fig.bbox.width and fig._suptitle.get_text().count("…") == 1


def test_the_timeline_of_an_empty_log_is_the_start_clip_only():
    tl = timeline([("Body", -1), ("Arm", 0)], [{"time": 0.0, "layer": "Body", "clip": "idle", "frame": 0,
                                               "event": "start"}], 2.0)  # fmt: skip
    assert isinstance(tl, Timeline)
    assert [(s.clip, s.own) for s in tl.lanes[0].segments] == [("idle", True)]
    assert [(s.start, s.end, s.clip, s.own) for s in tl.lanes[1].segments] == [(0.0, 2.0, "idle", False)]


def test_a_viewer_tabs_events_json_is_the_events_file_of_what_it_played(sample_graph_path, tmp_path):
    """The viewer's `events.json` link (in its hello) is an events file `mlmg plot timeline` reads:
    its length is the frames the tab played, its lanes take the command the tab ran."""
    from fastapi.testclient import TestClient

    from mlmg.apps.server import create_app

    def text(ws, want: str) -> dict:  # noqa: ANN001 - a test websocket
        for _ in range(2000):
            message = ws.receive()
            if message.get("text") is not None and json.loads(message["text"])["type"] == want:
                return json.loads(message["text"])
        raise AssertionError(f"no {want!r} message")

    command = "walk_normal with Upper-Body guide_normal"
    with TestClient(create_app(graph_path=sample_graph_path, max_sessions=1)) as client:
        with client.websocket_connect("/ws") as ws:
            hello = text(ws, "hello")
            ws.send_json({"type": "pause", "paused": True})
            text(ws, "reply")
            ws.send_json({"type": "script", "text": command})
            text(ws, "reply")
            ws.send_json({"type": "step", "frames": 240})
            while not text(ws, "reply")["message"].startswith("stepped"):
                pass
            response = client.get(hello["events"])
            assert response.status_code == 200 and "attachment" in response.headers["content-disposition"]
            (tmp_path / "tab.events.json").write_bytes(response.content)
            tl = read_timeline(tmp_path / "tab.events.json")
        assert client.get(hello["events"]).status_code == 404  # gone with its page
    played = json.loads(response.content)
    assert tl.seconds == pytest.approx(played["seconds"]) and played["seconds"] >= 240 / played["fps"]
    assert [f.text for f in tl.commands] == [command]
    upper = next(lane for lane in tl.lanes if lane.name == "Upper-Body")
    assert any(s.own and s.clip == "guide_normal" for s in upper.segments), upper.segments
