"""One character's steering, run before each of its steps: it re-plans the Full-Body track's next
transition every ``DECIDE_EVERY`` frames (``planner.choose``, among the clips that were asked),
turns the root toward the goal by a bounded heading warp, and on arrival stops in a standing clip
(``stop``) or lets what was asked play on. Only the root layer is touched; parts keep their own
commands.

The warp turns the Full-Body track's alignment about the root's ground point by at most
``max_turn_degrees`` a second, only while the root moves (faster than ``MOVING_SHARE`` of the
asked clips' speed); inside a blend, its frames still to come turn too (they were aligned when
it started). The foot lock holds the planted feet where they are meanwhile.

Arrival (a point, or a path's end): within reach, the ways into a standing clip
(``planner.stops``: one transition, or one more into an asked clip first) are weighed by where
the root comes to rest; once some rest within ``radius`` and land early enough that later ones
are in sight too, the nearest (then the cleanest) is taken as the track's plan. Without one, the
soonest ways to stand through any number of asked clips (``planner.soonest_stops``) are weighed
by how far from the root they rest against the target; the warp then turns the chosen one's rest
point onto the target. Near a stop, the plan prefers landings from which a stop comes soon
(``SteerGraph.stop_time``), and begins that earlier where the soonest stop is far (a walk style
that only leads to other walks). A character with no way at all is sent to a standing clip by an
ordinary request once within ``radius``. The goal is reached when the standing clip plays; a new goal sends the track
back to the clips asked before the stop.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from mlmg.runtime.controller import requests
from mlmg.runtime.controller.planning import LOOP_LOOKAHEAD
from mlmg.runtime.controller.track import Mode, Track
from mlmg.runtime.steering.aim import Path, aim
from mlmg.runtime.steering.goal import Goal, HeadingGoal, PathGoal, PointGoal, Stick
from mlmg.runtime.steering.goal import target as goal_target
from mlmg.runtime.steering.planner import (
    COST_WEIGHT,
    HORIZON_SECONDS,
    SECOND_STOP_SECONDS,
    SEEN_SECONDS,
    SteerGraph,
    choose,
    plan_rest,
    soonest_stops,
    stops,
)
from mlmg.runtime.steering.root import turned, turned_blend, world_root
from mlmg.runtime.steering.trajectory import wrap

if TYPE_CHECKING:
    from mlmg.runtime.controller.state import State

DECIDE_EVERY = 3  # frames between decisions
MAX_TURN_DEGREES = 120.0  # the heading warp's bound, degrees a second
TURN_GAIN = 5.0  # per second: the warp closes this share of the facing error a second, up to the bound
MOVING_SHARE = 0.3  # the warp acts while the root moves faster than this share of the asked speed
LOOKAHEAD_SECONDS = 0.6  # a path is pursued toward the point this far ahead along it
STOP_COST_WEIGHT = 1.0  # a stop's transition costs against how near it rests (a share of the radius)
APPROACH_SECONDS = 3.0  # within this many seconds' walk of a stop, the plan prefers clips that can stop
FAR_SECONDS = 2.0  # a stop past what stops() sees is looked for this much earlier than the soonest takes
FAR_TOLERANCE = 2.0  # such a stop may rest this many radii off (its ways are few)
LATE_SHARE = 0.7  # a stop whose landing lies past this share of the horizon waits: a later one may rest nearer


class Steerer:
    """The steering of one character (see the module docstring); ``goal`` None: off."""

    def __init__(
        self,
        max_turn_degrees: float = MAX_TURN_DEGREES,
        turn_gain: float = TURN_GAIN,
        plan: bool = True,
        cost_weight: float = COST_WEIGHT,
    ):
        self.goal: Goal | None = None
        self.reached = False
        self.max_turn = math.radians(max_turn_degrees)
        self.turn_gain = turn_gain
        # False: warp only, and a standing clip requested within the radius (the baseline that
        # turns the root to face the goal)
        self.plan = plan
        self.cost_weight = cost_weight  # the planner's weight of a transition's cost
        self._path: Path | None = None
        self._progress = 0.0
        self._asked: tuple[int, ...] = ()  # the Full-Body clips asked, kept while stopped in a standing one
        self._stopping = False
        self._aim_rest = False  # a stop by soonest_stops: the warp turns its rest point onto the target
        self._speed = 0.0
        self._tables: tuple[tuple[int, ...], SteerGraph, tuple[np.ndarray, np.ndarray, float]] | None = None
        self.decisions = 0  # plans and stop searches made so far (for the benchmark's timing)
        self.turned = 0.0  # radians of heading warp applied so far

    @property
    def stopping(self) -> bool:
        """On the way into a standing clip (arrival), not yet there."""
        return self._stopping

    @property
    def active(self) -> bool:
        return self.goal is not None and not self.reached

    def set_goal(self, state: State, goal: Goal | None) -> None:
        """Steer toward ``goal`` from the next step on (None: stop steering; what plays plays on).
        A character stopped by an earlier arrival is sent back to what was asked then."""
        self.goal, self.reached, self._progress = goal, False, 0.0
        self._path = Path(goal.points) if isinstance(goal, PathGoal) else None
        track = state.tracks[state.root]
        if goal is not None and self._asked and not _stands(goal):
            requests.request(state, state.root, list(self._asked))
            self._asked = ()
        self._stopping = self._aim_rest = False
        if goal is not None:
            state.log(state.root, "goal", _describe(goal))
        elif track.plan and track.arrived:  # our plan: drop it, the track loops as it would
            track.plan = []

    # --- every step ------------------------------------------------------------------------

    def before_step(self, state: State) -> None:
        """Decide and warp for the step about to be made: what it sets on the root track (its
        plan, home, alignment, blend) is what the step plays."""
        goal = self.goal
        if goal is None or self.reached:
            return
        sg = SteerGraph.of(state.graph)
        track = state.tracks[state.root]
        if track.mode is not Mode.PLAY:
            return
        if self._stopping:
            if track.pending is None and track.blend is None and not track.plan and sg.is_standing[track.clip]:
                self._arrive(state)
            elif self._aim_rest and track.blend is None and track.plan:
                self._warp_rest(state, sg)
            return
        now = world_root(sg.traj, track, sg.table, state.settings.blending == "inertialize")
        homes = asked(track)
        self._speed = self._clips(sg, homes)[2]
        if self._path is not None:
            ahead = self._speed * (HORIZON_SECONDS + 1.0)  # the farthest a step's projection may move on
            here = self._path.project(np.array([now[0]]), np.array([now[1]]), self._progress, self._progress + ahead)
            self._progress = float(here[0][0])
        if self._arrival(state, sg, now):
            return
        self._warp(state, sg, now)
        if self.plan and track.blend is None and track.pending is None and track.arrived:
            self._decide(state, sg, now, homes)

    def _arrival(self, state: State, sg: SteerGraph, now: tuple[float, float, float]) -> bool:
        """Reached, or stopping toward the target now?"""
        goal, track = self.goal, state.tracks[state.root]
        if isinstance(goal, HeadingGoal):
            if abs(math.remainder(goal.heading - now[2], math.tau)) <= goal.tolerance:
                self._arrive(state)
                return True
            return False
        if isinstance(goal, Stick):
            if goal.speed <= 0 and not sg.is_standing[track.clip]:
                return self._stop(state, sg, now, (now[0], now[1]), np.inf)
            return False
        assert isinstance(goal, PointGoal | PathGoal)
        target = goal_target(self.goal)
        assert target is not None
        if self._path is not None and self._progress < self._path.total - self._speed * (HORIZON_SECONDS + 1.0):
            return False
        distance = math.hypot(target[0] - now[0], target[1] - now[1])
        if not goal.stop:
            if distance <= goal.radius:
                self._arrive(state)
                return True
            return False
        if track.blend is not None or state.n_steps % DECIDE_EVERY != 1:  # one frame in three, between plans
            return False
        wait = self._wait(sg, track)
        if distance > self._speed * (max(wait, SEEN_SECONDS) + FAR_SECONDS * (wait > SEEN_SECONDS)) + goal.radius:
            return False
        return self._stop(state, sg, now, target, goal.radius, late=distance > goal.radius)

    def _wait(self, sg: SteerGraph, track: Track) -> float:
        """Seconds until the soonest stop from the track's frame (``SteerGraph.stop_time``)."""
        return float(self._clips(sg, asked(track))[1][sg.traj.row_at(track.clip, int(track.frame))])

    def _clips(self, sg: SteerGraph, clips: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray, float]:
        """``clips`` as a mask over the graph's clips, their stop table and their mean speed, kept
        while the same clips are asked (every member of a crowd asks this each step)."""
        if self._tables is None or self._tables[0] != clips or self._tables[1] is not sg:
            mask = np.zeros(sg.present.size, dtype=bool)
            mask[list(clips)] = True
            speed = float(np.mean(sg.traj.clip_speed[list(clips)])) or 1.0
            self._tables = (clips, sg, (mask, sg.stop_time(mask), speed))
        return self._tables[2]

    def _stop(self, state: State, sg: SteerGraph, now: tuple, target: tuple, radius: float, late: bool = False) -> bool:
        """Take the way into a standing clip (``planner.stops``) that rests within ``radius`` of
        ``target``, nearness first, then the cleaner transitions (with ``late``, only if it lands
        early enough that a later one is in sight too); within ``radius`` with none, request a
        standing clip. True once stopping."""
        track = state.tracks[state.root]
        if track.pending is not None or not track.arrived:
            return False
        allowed = self._clips(sg, asked(track))[0]
        first, second, rest, seconds, cost = stops(sg, track.clip, track.frame, track.align, target, allowed)
        self.decisions += 1
        reach = HORIZON_SECONDS + np.where(second >= 0, SECOND_STOP_SECONDS, 0.0)
        ok = (rest <= radius) & (seconds <= LATE_SHARE * reach if late else True)
        if self.plan and ok.any():
            # nearness first, then the cleaner transitions, among those in time
            best = int(np.argmin(np.where(ok, rest / radius + STOP_COST_WEIGHT * cost, np.inf)))
            plan = [int(first[best])] + ([int(second[best])] if second[best] >= 0 else [])
            self._commit_stop(state, sg, plan, float(rest[best]))
            return True
        at = math.hypot(target[0] - now[0], target[1] - now[1])
        if self.plan and radius < np.inf and self._stop_soonest(state, sg, now, target, radius):
            return True
        if at <= radius or radius == np.inf:
            self._asked = self._asked or asked(track)
            requests.request(state, state.root, [int(c) for c in sg.standing])
            self._stopping = True
            return True
        return False

    def _stop_soonest(self, state: State, sg: SteerGraph, now: tuple, target: tuple, radius: float) -> bool:
        """When ``stops`` has no way in time: the soonest ways to stand from here or past each
        transition in the horizon (``soonest_stops``, up to ``STOP_HOPS`` transitions). One that
        rests as far from the root as the target does (within ``radius``; ``FAR_TOLERANCE`` radii
        when even the soonest stop lies past what ``stops`` sees) and whose bearing the warp can
        turn onto the target at half its bound before it lands; once every way rests past the
        target, the nearest. The warp then turns its rest point onto the target (``_warp_rest``).
        True once stopping."""
        track = state.tracks[state.root]
        plans, rx, rz, seconds, cost = soonest_stops(
            sg, track.clip, track.frame, track.align, self._clips(sg, asked(track))[0]
        )
        self.decisions += 1
        if not len(plans):
            return False
        distance = math.hypot(target[0] - now[0], target[1] - now[1])
        reach = np.hypot(rx - now[0], rz - now[1])
        gap = np.abs(reach - distance)
        off = np.abs(wrap(np.arctan2(target[0] - now[0], target[1] - now[1]) - np.arctan2(rx - now[0], rz - now[1])))
        # past what stops() sees, ways are few (Bandai's walk_musical: an exit every second or two)
        within = radius * (FAR_TOLERANCE if self._wait(sg, track) > SEEN_SECONDS else 1.0)
        ok = (gap <= within) & (off <= 0.5 * self.max_turn * seconds)
        if ok.any():
            best = int(np.argmin(np.where(ok, gap / within + STOP_COST_WEIGHT * cost, np.inf)))
        elif reach.min() > distance + radius:  # every way rests past the target: later ones only further
            best = int(np.argmin(gap))
        else:
            return False
        plan = [int(e) for e in plans[best] if e >= 0]
        self._commit_stop(state, sg, plan, float(math.hypot(rx[best] - target[0], rz[best] - target[1])))
        self._aim_rest = True
        return True

    def _warp_rest(self, state: State, sg: SteerGraph) -> None:
        """During a long stop: turn the root, within the bound, so its rest point lies toward the target."""
        track = state.tracks[state.root]
        now = world_root(sg.traj, track, sg.table, state.settings.blending == "inertialize")
        rx, rz = plan_rest(sg, track.clip, track.frame, track.align, track.plan)
        target = goal_target(self.goal)
        assert target is not None
        error = math.remainder(
            math.atan2(target[0] - now[0], target[1] - now[1]) - math.atan2(rx - now[0], rz - now[1]), math.tau
        )
        step = max(-self.max_turn, min(self.max_turn, self.turn_gain * error)) / state.fps
        track.align = turned(track.align, step, now[0], now[1])
        self.turned += abs(step)

    def _commit_stop(self, state: State, sg: SteerGraph, plan: list[int], rest: float) -> None:
        """Take ``plan`` (ending in a standing clip) as the track's way, as a request's would be."""
        track = state.tracks[state.root]
        self._asked = self._asked or asked(track)
        track.plan, track.home = plan, int(sg.table.dst_clip[plan[-1]])
        track.homes, track.arrived = tuple(int(c) for c in sg.standing), False
        self._stopping = True
        via = ", ".join(state.clip_names[int(sg.table.dst_clip[e])] for e in plan[:-1])
        via = f" via {via}" if via else ""
        state.log(state.root, "steer-stop", f"rests {rest:.1f} from the target{via}")

    def _arrive(self, state: State) -> None:
        self.reached, self._stopping, self._aim_rest = True, False, False
        state.log(state.root, "goal-reached", _describe(self.goal))

    def _warp(self, state: State, sg: SteerGraph, now: tuple[float, float, float]) -> None:
        """Turn the root toward the desired facing, within the bound, while it moves."""
        track = state.tracks[state.root]
        row = sg.traj.row_at(track.clip, int(track.frame))
        if sg.traj.speed[row] < MOVING_SHARE * self._speed:
            return
        want = self._facing(now)
        if want is None:
            return
        error = math.remainder(want - now[2], math.tau)  # wrapped, in plain Python (every step)
        step = max(-self.max_turn, min(self.max_turn, self.turn_gain * error)) / state.fps
        if step == 0.0:
            return
        if track.blend is not None:  # its frames still to come turn with the track
            shown = track.blend_t
            track.blend = turned_blend(state.graph, track.blend, shown, step, now[0], now[1])
            track.blend_t = shown
        track.align = turned(track.align, step, now[0], now[1])
        self.turned += abs(step)

    def _facing(self, now: tuple[float, float, float]) -> float | None:
        """Which way the root should face now (None: no preference)."""
        goal = self.goal
        if isinstance(goal, Stick):
            return math.atan2(*goal.direction) if goal.speed > 0 else None
        if isinstance(goal, HeadingGoal):
            return goal.heading
        if self._path is not None:
            x, z = self._path.at(np.array(self._progress + LOOKAHEAD_SECONDS * self._speed))
            tx, tz = float(x), float(z)
        else:
            target = goal_target(self.goal)
            assert target is not None
            tx, tz = target
        if math.hypot(tx - now[0], tz - now[1]) < 1e-6:
            return None
        return math.atan2(tx - now[0], tz - now[1])

    def _decide(self, state: State, sg: SteerGraph, now: tuple[float, float, float], homes: tuple[int, ...]) -> None:
        """Re-plan the track's next transition among the asked clips, every few frames."""
        track = state.tracks[state.root]
        last = state.features.last_node_frame(state.root, track.clip) - LOOP_LOOKAHEAD * state.fps
        ending = track.frame + DECIDE_EVERY + 2 >= last
        if state.n_steps % DECIDE_EVERY and not (ending and not track.plan):
            return
        allowed, stop_time, _ = self._clips(sg, homes)
        goal, path, progress, speed = self.goal, self._path, self._progress, self._speed
        assert goal is not None
        speed_aim = goal.speed if isinstance(goal, Stick) else speed
        reach = 2 * (HORIZON_SECONDS + 1.0) * speed  # how far along a path a landing may project

        def desired(x: np.ndarray, z: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            return aim(goal, path, progress, speed_aim, x, z, tau, reach)

        target = goal_target(self.goal)
        approach = isinstance(goal, PointGoal | PathGoal) and goal.stop and target is not None
        if approach:  # near: within 3 s, or the time the soonest stop takes from here and 2 s more
            near = speed * max(APPROACH_SECONDS, self._wait(sg, track) + SEEN_SECONDS)
            approach = math.hypot(target[0] - now[0], target[1] - now[1]) < near
        self.decisions += 1
        found = choose(sg, track.clip, track.frame, track.align, now, allowed, desired, max(speed, 1e-6), not ending,
                       stop_time if approach else None, self.cost_weight)  # fmt: skip
        if found is None:
            return
        if found.edge < 0:
            track.plan = []
        else:
            track.plan, track.home = [found.edge], int(sg.table.dst_clip[found.edge])


def asked(track: Track) -> tuple[int, ...]:
    """The clips a track was asked for: those that answer its request, else its home."""
    return tuple(track.homes or (track.home,))


def _stands(goal: Goal) -> bool:
    return isinstance(goal, Stick) and goal.speed <= 0


def _describe(goal: Goal | None) -> str:
    if isinstance(goal, PointGoal):
        return f"to ({goal.target[0]:.1f}, {goal.target[1]:.1f})"
    if isinstance(goal, PathGoal):
        return f"along {len(goal.points)} points"
    if isinstance(goal, HeadingGoal):
        return f"face {math.degrees(goal.heading):.0f} degrees"
    if isinstance(goal, Stick):
        return f"stick ({goal.direction[0]:.2f}, {goal.direction[1]:.2f}) at {goal.speed:.1f}"
    return ""
