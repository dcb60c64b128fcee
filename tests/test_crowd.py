"""A crowd steps many characters in one call and each plays exactly what it would play alone."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import break_on_next_step

from mlmg.runtime.controller import Controller, Settings
from mlmg.runtime.crowd import Crowd, CrowdStepError
from mlmg.script.runner import ScriptRunner

# (start clip, start frame, seed, {frame: command}): different layers, timings and returns
CHARACTERS = [
    ("walk_normal", None, 0, {0: "WALK with Upper-Body TALK with Left-Arm WAVE", 200: "IDLE"}),
    ("walk_happy", 40, 1, {10: "WALK with Upper-Body WAVE", 150: "IDLE with Upper-Body TALK"}),
    ("bye_happy", None, 2, {0: "WALK", 120: "RUN"}),
    ("guide_normal", None, 3, {30: "IDLE with Upper-Body WAVE with Left-Arm POINT", 260: "WALK"}),
    ("run_proud", None, 4, {}),
]
FRAMES = 360
LEAVES_AT, JOINS_AT = 100, 180  # character 1 leaves the crowd, a new one joins


@pytest.mark.parametrize(
    ("settings", "blend_ins"),
    [(Settings(), False), (Settings(fade_in_seconds=0.4), True)],
    ids=["default", "blend-ins"],
)
def test_crowd_equals_separate_controllers_frame_for_frame(sample_graph, settings, blend_ins):
    g = sample_graph
    crowd = Crowd(g, settings, capacity=2)  # grows as characters join
    together, alone = {}, {}
    for i, (clip, frame, seed, _) in enumerate(CHARACTERS):
        together[i] = ScriptRunner(crowd.add(clip, frame=frame, seed=seed), record=False)
        alone[i] = ScriptRunner(Controller(g, clip, frame=frame, seed=seed, settings=settings), record=False)
    scripts = {i: c[3] for i, c in enumerate(CHARACTERS)}
    compared, most_layers = 0, 0
    for frame in range(FRAMES):
        if frame == LEAVES_AT:
            crowd.remove(together.pop(1).controller)
            alone.pop(1)
        if frame == JOINS_AT:
            together[9] = ScriptRunner(crowd.add("walk_proud", seed=9), record=False)
            alone[9] = ScriptRunner(Controller(g, "walk_proud", seed=9, settings=settings), record=False)
            scripts[9] = {JOINS_AT: "WALK with Upper-Body TALK"}
        for i in together:
            if frame in scripts[i]:
                together[i].submit(scripts[i][frame])
                alone[i].submit(scripts[i][frame])
        rot, trans = crowd.step()
        assert rot.shape == (len(together), g.skeleton.n_joints, 4)
        for i, runner in together.items():
            row = crowd.members.index(runner.controller)
            runner.played(rot[row], trans[row])
            a_rot, a_trans = alone[i].step()
            np.testing.assert_array_equal(rot[row], a_rot)
            np.testing.assert_array_equal(trans[row], a_trans)
            compared += 1
            most_layers = max(most_layers, sum(runner.controller.active(li) for li in range(len(g.layers))))
    for i, runner in together.items():
        mine, theirs = runner.controller, alone[i].controller
        assert [e.as_dict() for e in mine.events] == [e.as_dict() for e in theirs.events]
        assert mine.taken == theirs.taken and mine.status() == theirs.status()
    assert compared == sum(len(together) if f >= JOINS_AT else 4 if f >= LEAVES_AT else 5 for f in range(FRAMES))
    assert most_layers == 3
    faded = any(e.event == "fade-in" for runner in together.values() for e in runner.controller.events)
    assert faded == blend_ins  # with the short bound, parts' requests blend in (none do on the sample otherwise)


def test_a_crowd_steps_only_the_members_asked_for(sample_graph):
    crowd = Crowd(sample_graph)
    a, b = crowd.add("walk_normal", seed=0), crowd.add("walk_happy", seed=1)
    rot, _ = crowd.step()
    held = rot[1].copy()
    rot, _ = crowd.step([a])
    assert a.n_steps == 2 and b.n_steps == 1
    np.testing.assert_array_equal(rot[1], held)
    with pytest.raises(ValueError):
        crowd.remove(Controller(sample_graph, "walk_normal"))


def test_one_members_failure_leaves_the_others_stepped(sample_graph, monkeypatch):
    crowd = Crowd(sample_graph)
    members = [crowd.add("walk_normal", seed=i) for i in range(3)]
    alone = Controller(sample_graph, "walk_normal", seed=2)
    broken = members[1]
    break_on_next_step(monkeypatch, broken, "this one breaks")
    with pytest.raises(CrowdStepError) as failed:
        crowd.step()
    assert [m for m, _ in failed.value.failures] == [broken]
    assert "this one breaks" in str(failed.value)
    crowd.remove(broken)
    np.testing.assert_array_equal(crowd.poses[0][1], alone.step()[0])  # the last member, moved up
    assert members[0].n_steps == members[2].n_steps == 1


def _snapshot(controller: Controller) -> list[tuple]:
    return [(t.mode, t.clip, t.frame, t.rate, t.align, t.plan, t.blend_t, t.home) for t in controller.tracks] + [
        (controller.n_steps, controller.frames_played.tolist())
    ]


def test_a_member_that_leaves_keeps_its_state_and_the_one_moved_into_its_row_its_own(sample_graph):
    """Rows are the characters' state: removing a member moves the last one into its row, and
    neither reads the other's afterwards (the one that left keeps a copy of its own)."""
    crowd = Crowd(sample_graph, capacity=4)
    first, middle, last = (crowd.add(clip, seed=i) for i, clip in enumerate(("walk_normal", "bye_happy", "run_proud")))
    first.request("Upper-Body", "call_normal")
    for _ in range(60):
        crowd.step()
    kept_first, kept_last = _snapshot(first), _snapshot(last)
    crowd.remove(first)
    assert crowd.members == [last, middle]
    assert _snapshot(first) == kept_first and _snapshot(last) == kept_last
    for _ in range(30):
        crowd.step()
    assert _snapshot(first) == kept_first  # no longer stepped, and not an alias of the row it left
    assert last.n_steps == kept_last[-1][0] + 30
