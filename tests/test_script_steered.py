"""Motion Script goals played on the controller: a goal goes to Controller.set_goal as its command
starts (TURN and FACE made absolute there), a goal command without `for` lasts until the goal is
reached, one not reached in time is reported, and a motion without a goal ends the runner's goal."""

from __future__ import annotations

import math

import pytest

from mlmg.runtime.controller import Controller
from mlmg.runtime.steering.goal import PointGoal
from mlmg.script import parse_script
from mlmg.script.runner import ScriptRunner


def ahead(controller: Controller, metres: float, left_degrees: float = 0.0) -> tuple[float, float]:
    """A point ``metres`` from the root (the sample is in cm), ``left_degrees`` left of its heading."""
    x, z = controller.root_position()
    h = controller.root_heading() + math.radians(left_degrees)
    return x + 100.0 * metres * math.sin(h), z + 100.0 * metres * math.cos(h)


def heading_error(a: float, b: float) -> float:
    return abs(math.remainder(a - b, math.tau))


def test_a_goal_without_for_lasts_until_the_root_arrives_and_stands(sample_graph):
    controller = Controller(sample_graph, start="walk_normal", seed=0)
    x, z = ahead(controller, 4.0, 30.0)
    runner = ScriptRunner(controller)
    calls = []
    set_goal = controller.set_goal
    controller.set_goal = lambda goal: (calls.append(goal), set_goal(goal))[1]
    script = parse_script(f"WALK to ({x / 100:.3f} m, {z / 100:.3f} m)\nUpper-Body WAVE for 1 sec\n")
    resolutions = runner.resolve_script(script)
    runner.run(resolutions, tail_seconds=0.0, limit_seconds=60.0)
    assert not runner.problems
    (goal,) = calls  # set once, as the command started; the parts-only line leaves it
    assert isinstance(goal, PointGoal) and goal.stop and goal.target == pytest.approx((x, z), abs=0.1)
    px, pz = controller.root_position()
    assert math.hypot(px - x, pz - z) <= 50.0
    events = [(e.event, e.layer) for e in controller.events]
    reached = events.index(("goal-reached", "Full-Body"))
    upper = next(i for i, (event, layer) in enumerate(events) if layer == "Upper-Body" and event == "request")
    assert reached < upper  # the next line started once the root had arrived


def test_turn_is_made_from_the_heading_at_the_start_and_done_when_faced(sample_graph):
    controller = Controller(sample_graph, start="walk_normal", seed=2)
    for _ in range(15):
        controller.step()
    start = controller.root_heading()
    runner = ScriptRunner(controller)
    runner.run(runner.resolve_script(parse_script("TURN left 90\n")), tail_seconds=0.0, limit_seconds=20.0)
    assert not runner.problems and controller.goal_reached()
    assert heading_error(controller.root_heading(), start + math.pi / 2) <= math.radians(10)


def test_face_turns_toward_the_point(sample_graph):
    """The heading is the one toward the point from where the root is as the command starts."""
    controller = Controller(sample_graph, start="walk_normal", seed=3)
    target = ahead(controller, 5.0, -120.0)
    x, z = controller.root_position()
    runner = ScriptRunner(controller)
    runner.run(runner.resolve_script(parse_script(f"FACE ({target[0]:.1f}, {target[1]:.1f})")), 0.0, 20.0)
    assert not runner.problems and controller.goal_reached()
    assert heading_error(controller.root_heading(), math.atan2(target[0] - x, target[1] - z)) <= math.radians(10)


def test_a_goal_not_reached_in_time_is_reported(sample_graph):
    controller = Controller(sample_graph, start="walk_normal", seed=0)
    runner = ScriptRunner(controller)
    far = ahead(controller, 100.0)
    runner.run(runner.resolve_script(parse_script(f"WALK to ({far[0]:.0f}, {far[1]:.0f})\nIDLE")), 0.0, 2.0)
    text = f"WALK to ({far[0]:.0f}, {far[1]:.0f})"
    assert runner.problems == [
        f"stopped at the run's 2 s limit: line 1 ({text}) did not reach its goal; the 1 command after it did not play"
    ]
    assert runner.queue  # IDLE never started


def test_a_motion_without_a_goal_ends_the_goal_and_parts_alone_keep_it(sample_graph):
    controller = Controller(sample_graph, start="walk_normal", seed=0)
    runner = ScriptRunner(controller)
    calls = []
    set_goal = controller.set_goal
    controller.set_goal = lambda goal: (calls.append(goal), set_goal(goal))[1]
    runner.submit("WALK to (50 m, 0) for 1 sec")
    runner.submit("Upper-Body WAVE")
    assert len(calls) == 1 and isinstance(calls[0], PointGoal) and not calls[0].stop
    runner.submit("IDLE")
    assert calls[1:] == [None]
    runner.submit("WAVE")  # no goal to end
    assert len(calls) == 2


