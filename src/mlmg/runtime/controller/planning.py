"""Committing a track to a plan: one answering a request, or the way on from a clip that ends."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from mlmg.errors import RequestError
from mlmg.runtime.controller import modes
from mlmg.runtime.controller.state import State
from mlmg.runtime.controller.track import Mode, Track
from mlmg.runtime.search import Landings, Plan

LOOP_LOOKAHEAD = 1.0  # seconds before a clip's last graph node at which its loop is planned
SHORT_LOOP_PENALTY = 60.0  # weighted seconds: a short loop is taken only when no longer one exists


def _cycles(state: State, li: int, landings: Landings) -> tuple[np.ndarray, np.ndarray]:
    """Frames each landing of a loop surely replays before the next loop (from the landing to
    where that loop is planned), and the cycle it makes (from the blend's start): back within
    one clip, on to where this loop leaves (the next may leave there again), else the same."""
    planned_at = state.features.layers[li].last_node[landings.clip] - LOOP_LOOKAHEAD * state.fps
    sure = planned_at - landings.frame
    back = (landings.from_clip == landings.clip) & (landings.from_frame >= landings.frame)
    return sure, np.where(back, np.maximum(landings.from_frame - landings.frame + state.window, sure), sure)


def _loop_preference(state: State, li: int) -> Callable[[Landings], np.ndarray]:
    """Extra weight per candidate landing of a loop, for variety (see ``_cycles``). One that
    surely replays less than ``min_loop_seconds`` weighs at least half of ``SHORT_LOOP_PENALTY``,
    so it is taken only when no longer one exists; among those, the longer its cycle the less,
    so a clip too short for the minimum still takes its longest loop, not its cheapest. A seeded
    jitter of up to ``loop_margin`` breaks near-ties."""
    settings = state.settings
    shortest = settings.min_loop_seconds * state.fps

    def penalty(landings: Landings) -> np.ndarray:
        sure, cycle = _cycles(state, li, landings)
        shortfall = np.clip(1.0 - cycle / shortest, 0.0, 1.0) if shortest > 0 else np.zeros(cycle.size)
        short = (sure < shortest) * (0.5 + 0.5 * shortfall)
        return SHORT_LOOP_PENALTY * short + settings.loop_margin * state.rng.random(cycle.size)

    return penalty


def _cycles_short(state: State, li: int, plan: Plan) -> bool:
    """Does the loop ``plan`` make a cycle shorter than ``min_loop_seconds``?"""
    cycle = _cycles(state, li, state.searches[li].landing(plan))[1][0]
    return bool(cycle < state.settings.min_loop_seconds * state.fps)


def adopt(state: State, track: Track, plan: Plan, homes: np.ndarray) -> None:
    """Follow ``plan`` to its target clip, which becomes the track's home; ``homes`` are all the
    clips that answer the request, where its loops may go."""
    track.plan = list(plan.transitions)
    track.home, track.homes = plan.target_clip, tuple(int(c) for c in homes)
    track.arrived = not plan.transitions
    names = state.clip_names
    if not plan.transitions:
        state.log(track.layer, "arrive", names[plan.target_clip])
        return
    table = state.graph.layers[track.layer].graph.transitions
    via = [names[track.clip]] + [names[int(table.dst_clip[e])] for e in plan.transitions]
    state.log(
        track.layer,
        "plan",
        f"{len(plan.transitions)} transitions, {plan.arrival:.2f} s, via {' -> '.join(via)}",
    )


def plan_loop(state: State, track: Track) -> None:
    """Commit to a clean way on from this clip, back home (the clip is ending, or a child needs to
    know where its parent will be); a child with no way on fades into its parent.

    For variety, landings that would replay less than ``min_loop_seconds`` before the next loop
    lose to longer ones, and ways on within ``loop_margin`` of the cheapest are drawn by the
    controller's seed, so long motion does not repeat the graph's shortest cycle. When home has
    no loop that long, the way on may lead to any clip that answers the track's request (a
    request for a tag: a short clip of it does not stutter while others could play), unless a
    part of the body plays its own motion: its way back needs the parent to keep to its clip
    (otherwise returns are slower: docs/benchmarks.md, "The controller's choices")."""
    li = track.layer
    search = state.searches[li]

    def way_on(homes: np.ndarray) -> Plan | None:
        return search.plan(track.clip, track.frame, homes, leave=True, smooth=True,
                           landing_penalty=_loop_preference(state, li))  # fmt: skip

    plan = way_on(np.array([track.home]))
    steady = any(state.tracks[c].mode is not Mode.FOLLOW for c in state.graph.tree.descendants[li])
    if len(track.homes) > 1 and not steady and (plan is None or _cycles_short(state, li, plan)):
        wider = way_on(np.array(track.homes))
        if wider is not None and (plan is None or not _cycles_short(state, li, wider)):
            plan = wider
    if plan is None:
        plan = search.plan(
            track.clip, track.frame, state.graph.layers[li].graph.clips_present(), leave=True, smooth=True
        )
    if plan is None or not plan.transitions:
        if li != state.root:
            modes.start_fade(state, track, "end of clip")
            return
        last = state.features.last_node_frame(li, track.clip)
        raise RequestError(f"{state.graph.layers[li].name}: dead end at {state.clip_names[track.clip]} frame {last}")
    track.plan, track.home = list(plan.transitions), plan.target_clip
    state.log(li, "loop", f"via {len(plan.transitions)} transitions")
