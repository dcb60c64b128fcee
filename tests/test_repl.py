"""The Motion Script REPL: driven for real in a pseudo-terminal (pexpect), plus its parts alone."""

from __future__ import annotations

import io
import json
import os
import sys

import numpy as np
import pexpect
import pytest

import mlmg
from mlmg.apps.repl import EVENT_LIMIT, MAX_CATCH_UP_S, PROMPT, Completer, Session
from mlmg.motion.skeleton import forward_kinematics

TIMEOUT = 20  # seconds for any one expectation; a session takes about 2 s


def spawn(graph_path, history) -> pexpect.spawn:
    code = f"from mlmg.apps.repl import run_repl; run_repl({str(graph_path)!r}, history_file={str(history)!r})"
    child = pexpect.spawn(
        sys.executable,
        ["-c", code],
        encoding="utf-8",
        timeout=TIMEOUT,
        dimensions=(50, 200),
        env={**os.environ, "TERM": "dumb", "HOME": str(history.parent)},  # never the user's history
    )
    child.expect_exact(PROMPT)
    return child


def command(child: pexpect.spawn, text: str) -> str:
    """Send a line, wait for the next prompt, return what was printed in between."""
    child.sendline(text)
    child.expect_exact(PROMPT)
    return child.before


def test_a_session_in_a_terminal(sample_graph_path, tmp_path):
    history = tmp_path / "history"
    child = spawn(sample_graph_path, history)
    assert "graphs Full-Body, Upper-Body, Left-Arm, Right-Arm" in child.before

    out = command(child, "WALK")
    assert "Full-Body   WALK: walk_happy" in out

    # a syntax error: message, caret under the bad word, and the prompt comes back
    out = command(child, "WALK wiht TALK")
    assert "error: column 11: expected 'and', 'with', 'for' or the end of the line after 'wiht'" in out
    assert "  WALK wiht TALK\r\n            ^" in out
    # a meaning error, never a traceback
    out = command(child, "Full-Body TALK")
    assert "error: column 11: 'TALK' is not a motion of Full-Body" in out and "Traceback" not in out

    assert "played 1 s" in command(child, ":play 1")

    # tab completion: the graph name, then a motion of that graph
    child.send("WALK with Upp\t")
    child.expect_exact("Upper-Body ")
    child.send("TA\t")
    child.expect_exact("TALK ")
    out = command(child, "")
    assert "Upper-Body  TALK: call_normal" in out

    command(child, ":play 2")
    out = command(child, ":status")
    assert "playing: WALK with Upper-Body TALK" in out
    rows = {row.split()[0]: row.split() for row in out.splitlines() if row.startswith("  ") and " frame " in row}
    assert set(rows) == {"Full-Body", "Upper-Body", "Left-Arm", "Right-Arm"}
    assert rows["Full-Body"][1] == "play" and rows["Left-Arm"][1] == "follow"

    out = command(child, ":explain TALK and IDLE")
    assert "IDLE -> Full-Body" in out and "TALK -> Upper-Body" in out and "why:" in out

    bvh = tmp_path / "out.bvh"
    out = command(child, f":save {bvh}")
    assert f"wrote {bvh}" in out
    clip = mlmg.load_bvh(bvh)
    assert clip.n_frames >= 3 * 30  # at least what :play played

    assert "unknown meta-command ':sav'; did you mean :save" in command(child, ":sav x.bvh")
    assert "meta-commands start with ':'" in command(child, "quit")

    child.sendline(":quit")
    child.expect(pexpect.EOF)
    child.close()
    assert child.exitstatus == 0
    saved = history.read_text()
    assert "WALK wiht TALK" in saved and ":quit" in saved


def test_end_of_input_leaves_cleanly(sample_graph_path, tmp_path):
    child = spawn(sample_graph_path, tmp_path / "history")
    child.sendeof()
    child.expect(pexpect.EOF)
    child.close()
    assert child.exitstatus == 0


# --- the parts alone ---------------------------------------------------------------------------


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_the_controller_plays_on_with_the_wall_clock_capped(sample_graph):
    clock, out = Clock(), io.StringIO()
    session = Session(sample_graph, start="walk_normal", out=out, clock=clock)
    clock.now = 2.0
    session.handle("WALK")
    assert session.recorder.count == 60  # 2 s at the prompt: 2 s of motion
    clock.now += 1000.0
    session.handle(":status")
    assert session.recorder.count == 60 + int(MAX_CATCH_UP_S * 30)
    session.handle(":play 1.5")
    assert session.recorder.count == 60 + int(MAX_CATCH_UP_S * 30) + 45
    assert not session.handle(":QUIT")


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        (":play", "error: usage: :play SECONDS"),
        (":play -1", "error: :play takes a number of seconds above 0 and at most 600"),
        (":play nan", "error: :play takes a number of seconds above 0 and at most 600"),
        (":play 1e9", "error: :play takes a number of seconds above 0 and at most 600"),
        (":save", "error: usage: :save FILE.bvh"),
        (":explain", "error: usage: :explain CMD"),
        (":sav x.bvh", "error: unknown meta-command ':sav'; did you mean :save"),
        ("WALKK", "error: column 1: unknown motion 'WALKK'"),
        ("WALK along (1, 2)", "error: column 6: a path needs at least two points"),
        ("WALK along nowhere.csv", "error: column 12: path file nowhere.csv: cannot read it"),
    ],
)
def test_a_bad_line_says_why_and_changes_nothing(sample_graph, bad, message):
    """The message is shown, the session goes on (handle is True), nothing plays and nothing
    is asked of any layer."""
    out = io.StringIO()
    session = Session(sample_graph, start="walk_normal", out=out, clock=Clock())
    session.handle("WALK")
    shown, steps, logged = len(out.getvalue()), session.controller.n_steps, session.controller.events.end
    assert session.handle(bad) is True
    assert message in out.getvalue()[shown:]
    assert session.controller.n_steps == steps and session.recorder.count == steps
    assert session.controller.events.end == logged  # no request, no release


def test_path_files_are_read_from_the_current_folder(sample_graph, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "p.csv").write_text("0, 0\n300, 400\n")
    out = io.StringIO()
    session = Session(sample_graph, start="walk_normal", out=out, clock=Clock())
    session.handle(":explain WALK along p.csv")
    assert "goal: the root follows the path in p.csv, 2 points, (0, 0) to (300, 400) cm" in out.getvalue()


def test_a_goal_is_shown_and_followed(sample_graph):
    out = io.StringIO()
    session = Session(sample_graph, start="walk_normal", out=out, clock=Clock())
    session.handle("WALK to (50 m, 0 m) with Upper-Body WAVE")
    assert "  goal: the root goes to (5000, 0) cm, (50, 0) m\n" in out.getvalue()
    session.handle(":play 1")
    session.handle(":status")
    assert "playing: WALK to (50 m, 0 m) with Upper-Body WAVE (" in out.getvalue()
    assert ", heading for its goal)" in out.getvalue()


def test_refusals_are_printed(sample_graph):
    out = io.StringIO()
    session = Session(sample_graph, start="respond_normal", out=out, clock=Clock())
    session.handle("Left-Arm WAVE")  # respond_normal is not in the Left-Arm graph
    assert "refused: Left-Arm: rule 1" in out.getvalue()


def test_a_late_refusal_is_printed(sample_graph):
    """guide_happy's frames past 34 are not in the Upper-Body graph, so a take-over there
    never finds a path: the request is refused after its timeout, while playing on (with the
    part's blend-in off: by default it would blend into bye_happy at once)."""
    out = io.StringIO()
    session = Session(sample_graph, start="guide_happy", out=out, clock=Clock())
    session.controller.settings.request_timeout = 0.3  # before guide_happy ends and the body moves on
    session.controller.settings.fade_in_seconds = float("inf")
    session.handle(":play 1.5")
    session.handle("Upper-Body bye_happy")
    assert "refused" not in out.getvalue()
    session.handle(":play 1")
    assert "refused: Upper-Body: no path to the target in time" in out.getvalue()


def test_the_recording_and_the_log_are_bounded(sample_graph, tmp_path):
    """:save writes the newest ``record_seconds`` of what played; the run log keeps its newest
    events; a default session is bounded too."""
    g = sample_graph
    out = io.StringIO()
    session = Session(g, start="walk_normal", out=out, clock=Clock(), record_seconds=1.0, event_limit=5)
    for line in ("WALK with Upper-Body TALK", ":play 2", "IDLE", ":play 1"):
        session.handle(line)
    assert session.recorder.count == 90 == session.controller.n_steps
    assert len(session.controller.events) == 5 < session.controller.events.end
    path = tmp_path / "tail.bvh"
    session.handle(f":save {path}")
    assert f"wrote {path}: 30 frames (1.0 s, the last of 3.0 s played)" in out.getvalue()
    saved = mlmg.load_bvh(path)
    rot, trans = session.controller.pose()  # the last frame played
    _, pos = forward_kinematics(g.skeleton, rot[None], trans[None])
    _, pos_saved = forward_kinematics(g.skeleton, saved.rotations[-1:], saved.translations[-1:])
    assert saved.n_frames == 30
    np.testing.assert_allclose(pos_saved, pos, atol=1e-3)
    assert Session(g, out=io.StringIO(), clock=Clock()).controller.events.limit == EVENT_LIMIT


def test_save_errors_are_messages(sample_graph, tmp_path):
    out = io.StringIO()
    session = Session(sample_graph, out=out, clock=Clock())
    session.handle(f":save {tmp_path / 'early.bvh'}")
    assert "nothing has played yet" in out.getvalue()
    session.handle(":play 0.5")
    missing = tmp_path / "no" / "such"
    session.handle(f":save {missing / 'dir.bvh'}")
    assert f"error: {missing / 'dir.bvh'}: the folder {missing} does not exist" in out.getvalue()
    (tmp_path / "kept.events.json").write_text("{}")
    (tmp_path / "kept.events.json").chmod(0o444)
    session.handle(f":save {tmp_path / 'kept.bvh'}")  # the pair's second file is read-only: neither is written
    assert f"error: {tmp_path / 'kept.events.json'}: the file is read-only" in out.getvalue()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept.events.json"]


def test_save_writes_the_events_file_beside_the_motion_as_run_does(sample_graph, tmp_path):
    """:save writes NAME.events.json with the motion, as `mlmg run` does: the metrics of what was
    saved, and the events in it (a tail's timed from its first frame)."""
    out = io.StringIO()
    session = Session(sample_graph, start="walk_normal", out=out, clock=Clock(), record_seconds=2.0)
    for line in ("WALK with Upper-Body TALK", ":play 3", "IDLE", ":play 2"):
        session.handle(line)
    path = tmp_path / "tail.bvh"
    session.handle(f":save {path}")
    events_path = tmp_path / "tail.events.json"
    assert f"wrote {path}: 60 frames (2.0 s, the last of 5.0 s played) and {events_path}" in out.getvalue()
    saved = json.loads(events_path.read_text())
    assert set(saved) == {"kind", "version", "layers", "fps", "seconds", "metrics", "source_foot_skating_ratio",
                          "problems", "events"}
    assert saved["metrics"]["frames"] == mlmg.load_bvh(path).n_frames == 60
    start = 90 / sample_graph.fps  # the first frame saved
    logged = [e.as_dict() for e in session.controller.events if e.time >= start - 1e-9]
    assert logged and [e["time"] for e in saved["events"]] == [round(e["time"] - start, 4) for e in logged]


@pytest.mark.parametrize(
    ("before", "partial", "offered"),
    [
        ("Upp", "Upp", ["Upper-Body"]),
        ("walk with upper-body ta", "ta", ["TALK"]),
        ("WALK ", "", ["along", "and", "for", "to", "with"]),  # WALK is no graph: only keywords follow
        ("WALK for 3 ", "", ["min", "sec"]),
        ("Left-Arm WA", "WA", ["walk_happy", "walk_normal", "walk_proud", "walk_tired", "WAVE"]),
        ("Sub WAVE_", "WAVE_", ["WAVE_BOTH"]),
        (":st", ":st", [":status"]),
        (":explain WALK w", "w", ["with"]),
        ("WALK wiht T", "T", ["to"]),  # a graph WALK's motion wiht: a goal may follow
        ("WALK wiht wiht T", "T", []),  # the input is already wrong: offer nothing
        ("WALK t", "t", ["to"]),
        ("WALK with Upper-Body TALK a", "a", ["and"]),  # no goal after `with`
        ("WALK a", "a", ["along", "and"]),
        ("TURN ", "", ["left", "right"]),
        ("tu", "tu", ["TURN"]),
        ("FA", "FA", ["FACE"]),
        ("WALK to (6 ", "", ["cm", "ft", "in", "m", "mm"]),
        ("TURN left 90 ", "", ["for", "with"]),
        ("WALK # a comment W", "W", []),
    ],
)
def test_completion_offers_what_the_grammar_takes(sample_graph, before, partial, offered):
    assert Completer(sample_graph).candidates(before) == (partial, offered)
