"""Steering: the root goes where it is told (a point, a path, a stick) on the sample graph, one
character or a crowd, while the Full-Body request still says what is played."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from mlmg.runtime.controller import Controller
from mlmg.runtime.controller.reference import ReferenceController
from mlmg.runtime.crowd import Crowd
from mlmg.runtime.steering.aim import Path
from mlmg.runtime.steering.goal import HeadingGoal, PathGoal, PointGoal
from mlmg.runtime.steering.planner import SteerGraph, standing_clips
from mlmg.script.runner import ScriptRunner

WALKS = ["walk_happy", "walk_normal", "walk_proud", "walk_tired"]
FPS = 30


def walking(graph, seed: int) -> Controller:
    c = Controller(graph, start=WALKS[seed % 4], seed=seed)
    c.request("Full-Body", WALKS)
    for _ in range(FPS):
        c.step()
    return c


def ahead(c: Controller, metres: float, turn_degrees: float) -> tuple[float, float]:
    """A point ``metres`` away (in cm, the sample's units), ``turn_degrees`` off the root's facing."""
    x, z = c.root_position()
    h = c.root_heading() + math.radians(turn_degrees)
    return x + 100 * metres * math.sin(h), z + 100 * metres * math.cos(h)


def run_until_reached(c: Controller, seconds: float) -> list[tuple[float, float]]:
    track = []
    for _ in range(int(seconds * FPS)):
        if c.goal_reached():
            break
        c.step()
        track.append(c.root_position())
    return track


def test_trajectory_leads_where_a_straight_walk_goes_and_goes_on_past_its_end(sample_graph):
    sg = SteerGraph.of(sample_graph)
    traj, walk = sg.traj, sample_graph.clip_index("walk_normal")
    start, end = int(traj.clip_start[walk]), int(traj.clip_start[walk + 1])
    row = start + 60
    # the walk goes straight along its facing: a second later the root is a second's walk ahead
    assert traj.future[row, -1, 1] == pytest.approx(traj.speed[row], rel=0.15)
    assert abs(traj.future[row, -1, 0]) < 0.1 * traj.speed[row]
    # from the last frame, the future goes on at the clip's end velocity instead of stopping
    assert np.linalg.norm(traj.future[end - 1, -1]) > 0.5 * traj.speed[end - 1]


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_arrival_within_the_bound_from_fixed_seeds(sample_graph, seed):
    rng = np.random.default_rng(seed)
    c = walking(sample_graph, seed)
    target = ahead(c, rng.uniform(3, 10), rng.uniform(-180, 180))
    c.set_goal(PointGoal(target, radius=25.0))
    run_until_reached(c, 30)
    assert c.goal_reached()
    x, z = c.root_position()
    assert math.hypot(x - target[0], z - target[1]) <= 50.0
    assert sample_graph.clip_names[c.effective(0)[0]] not in WALKS  # stopped in a standing clip


def test_a_path_that_turns_is_followed(sample_graph):
    c = walking(sample_graph, 1)
    x, z = c.root_position()
    h = c.root_heading()
    forward, left = np.array([math.sin(h), math.cos(h)]), np.array([math.cos(h), -math.sin(h)])
    # 4 m ahead, then a quarter circle of 2 m radius, then 4 m across: 6 m off the straight walk
    arc = [2 * (math.sin(a) * forward + (1 - math.cos(a)) * left) for a in np.linspace(0, math.pi / 2, 12)]
    points = np.array(
        [(x, z)] + [(x, z) + 100 * (4 * forward + p) for p in arc] + [(x, z) + 100 * (6 * forward + 6 * left)]
    )
    c.set_goal(PathGoal(points, radius=25.0))
    track = np.array(run_until_reached(c, 40))
    assert c.goal_reached()
    gap = Path(points).distance(track[:, 0], track[:, 1])
    assert gap.mean() <= 25.0
    assert gap.max() <= 75.0


def test_steer_turns_the_root_to_the_stick_and_zero_speed_stands(sample_graph):
    c = walking(sample_graph, 2)
    h = c.root_heading() + math.pi / 2  # a quarter turn from where it walks
    c.steer((math.sin(h), math.cos(h)), 120.0)
    start = np.array(c.root_position())
    for _ in range(3 * FPS):
        c.step()
    assert abs((c.root_heading() - h + math.pi) % (2 * math.pi) - math.pi) < math.radians(20)
    moved = np.array(c.root_position()) - start
    assert moved @ np.array([math.sin(h), math.cos(h)]) > 0.5 * np.linalg.norm(moved)
    c.steer((0.0, 0.0), 0.0)
    run_until_reached(c, 10)
    assert c.goal_reached()
    assert sample_graph.clip_names[c.effective(0)[0]] not in WALKS


def test_parts_keep_their_command_while_the_root_is_steered(sample_graph):
    c = Controller(sample_graph, start="walk_normal", seed=0)
    runner = ScriptRunner(c, record=False)
    runner.submit("WALK with Upper-Body WAVE")
    for _ in range(6 * FPS):
        runner.step()
    target = ahead(c, 6, 120)
    c.set_goal(PointGoal(target, radius=25.0, stop=False))
    waves = {sample_graph.clip_index(n) for n in ("bye_happy", "bye_normal", "bye_tired", "byebye_happy",
                                                  "byebye_normal", "byebye_tired")}  # fmt: skip
    upper = sample_graph.layer_index("Upper-Body")
    for _ in range(20 * FPS):
        if c.goal_reached():
            break
        runner.step()
        assert c.effective(upper)[0] in waves
    assert c.goal_reached()
    x, z = c.root_position()
    assert math.hypot(x - target[0], z - target[1]) <= 25.0


def test_a_crowd_takes_a_goal_per_character(sample_graph):
    crowd = Crowd(sample_graph)
    members, targets = [], []
    for i in range(3):
        m = crowd.add(WALKS[i], seed=i)
        m.request("Full-Body", WALKS)
        members.append(m)
    for _ in range(FPS):
        crowd.step()
    for i, m in enumerate(members):
        targets.append(ahead(m, 4 + 2 * i, -90 + 90 * i))
        m.set_goal(PointGoal(targets[-1], radius=25.0))
    for _ in range(30 * FPS):
        if all(m.goal_reached() for m in members):
            break
        crowd.step()
    for m, target in zip(members, targets, strict=True):
        assert m.goal_reached()
        x, z = m.root_position()
        assert math.hypot(x - target[0], z - target[1]) <= 50.0


def test_a_heading_goal_turns_the_walk_and_is_reached(sample_graph):
    c = walking(sample_graph, 0)
    heading = c.root_heading() - math.radians(100)
    c.set_goal(HeadingGoal(heading, tolerance=math.radians(10)))
    run_until_reached(c, 5)
    assert c.goal_reached()
    assert abs((c.root_heading() - heading + math.pi) % (2 * math.pi) - math.pi) <= math.radians(10)
    assert sample_graph.clip_names[c.effective(0)[0]] in WALKS  # no stop: what was asked plays on


def test_a_new_goal_after_a_stop_walks_again_what_was_asked(sample_graph):
    c = walking(sample_graph, 3)
    c.set_goal(PointGoal(ahead(c, 3, 0), radius=25.0))
    run_until_reached(c, 20)
    assert c.goal_reached()
    second = ahead(c, 4, 90)
    c.set_goal(PointGoal(second, radius=25.0))
    clips = set()
    for _ in range(30 * FPS):
        if c.goal_reached():
            break
        c.step()
        clips.add(sample_graph.clip_names[c.effective(0)[0]])
    assert c.goal_reached()
    assert clips & set(WALKS)
    x, z = c.root_position()
    assert math.hypot(x - second[0], z - second[1]) <= 50.0


def test_a_steered_character_plays_the_same_on_the_fast_path_and_the_reference(sample_graph):
    fast, slow = walking(sample_graph, 1), ReferenceController(sample_graph, start=WALKS[1], seed=1)
    slow.request("Full-Body", WALKS)
    for _ in range(FPS):
        slow.step()
    target = ahead(fast, 5, 135)
    for c in (fast, slow):
        c.set_goal(PointGoal(target, radius=25.0))
    for _ in range(15 * FPS):
        a, b = fast.step(), slow.step()
        np.testing.assert_allclose(a[0], b[0], atol=1e-9)
        np.testing.assert_allclose(a[1], b[1], atol=1e-6)
    assert fast.goal_reached() and slow.goal_reached()


def test_a_library_without_idle_tags_stops_in_its_slowest_clips():
    # three clips: a walk (120 cm/s), a gesture (8 cm/s) and a bow (15 cm/s), for a pelvis 90 cm up
    layer = SimpleNamespace(tags=[("WALK",), ("WAVE",), ("BOW",)])
    graph = SimpleNamespace(layers=[layer], root_layer=0, clips=[None] * 3)
    traj = SimpleNamespace(clip_speed=np.array([120.0, 8.0, 15.0]), pelvis_height=90.0)
    present = np.ones(3, dtype=bool)
    assert standing_clips(graph, traj, present).tolist() == [1, 2]
    layer.tags[2] = ("BOW", "IDLE")  # a tag says it: only the tagged clip
    assert standing_clips(graph, traj, present).tolist() == [2]


def test_the_stop_table_leads_by_its_transitions_into_a_standing_clip_in_the_time_it_says(sample_graph):
    sg = SteerGraph.of(sample_graph)
    t, traj = sg.table, sg.traj
    allowed = np.zeros(len(sample_graph.clips), dtype=bool)
    allowed[[sample_graph.clip_index(w) for w in WALKS]] = True
    time, via = sg.stop_time(allowed), sg.stop_via(allowed)
    rows = np.flatnonzero(allowed[traj.clip_of] & np.isfinite(time))
    assert rows.size > 0.5 * np.flatnonzero(allowed[traj.clip_of]).size  # most walking frames can stop
    for row in rows[:: max(1, rows.size // 200)]:
        at, spent = int(row), 0.0
        for _ in range(8):
            e = int(via[at])
            assert t.src_clip[e] == traj.clip_of[at] and t.src_frame[e] >= traj.frame_of[at]
            if sg.is_standing[t.dst_clip[e]]:  # counted to the stop's transition
                spent += (t.src_frame[e] - traj.frame_of[at]) / sg.fps
                break
            assert allowed[t.dst_clip[e]]  # through the asked clips only
            spent += (t.src_frame[e] + sg.window - traj.frame_of[at]) / sg.fps
            at = int(sg.dst_row[e])
        else:
            raise AssertionError(f"row {row}: no standing clip within 8 transitions")
        assert spent == pytest.approx(time[row], abs=1e-9)
