"""Committing a track to a plan: one answering a request, or the way on from a clip that ends."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from mlmg.errors import RequestError
from mlmg.runtime.controller import modes
from mlmg.runtime.controller.state import State
from mlmg.runtime.controller.track import Track
from mlmg.runtime.search import Plan

LOOP_LOOKAHEAD = 1.0  # seconds before a clip's last graph node at which its loop is planned
SHORT_LOOP_PENALTY = 60.0  # weighted seconds: a short loop is taken only when no longer one exists


def _loop_preference(state: State, li: int, home: int) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """Extra weight per candidate landing in ``home``: a short replay before the next loop is
    penalized, and a seeded jitter of up to ``loop_margin`` breaks near-ties."""
    settings = state.settings
    replay = state.features.last_node_frame(li, home) - LOOP_LOOKAHEAD * state.fps
    shortest = settings.min_loop_seconds * state.fps

    def penalty(frames: np.ndarray, arrival: np.ndarray) -> np.ndarray:
        short = (replay - frames) < shortest
        return SHORT_LOOP_PENALTY * short + settings.loop_margin * state.rng.random(frames.size)

    return penalty


def adopt(state: State, track: Track, plan: Plan) -> None:
    """Follow ``plan`` to its target clip, which becomes the track's home."""
    track.plan = list(plan.transitions)
    track.home = plan.target_clip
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

    For variety, landings that would replay less than ``min_loop_seconds`` of home before the
    next loop lose to longer ones, and ways on within ``loop_margin`` of the cheapest are drawn
    by the controller's seed, so long motion does not repeat the graph's shortest cycle."""
    li = track.layer
    search = state.searches[li]
    plan = search.plan(
        track.clip, track.frame, np.array([track.home]), leave=True, smooth=True,
        landing_penalty=_loop_preference(state, li, track.home),
    )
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
    track.plan = list(plan.transitions)
    state.log(li, "loop", f"via {len(plan.transitions)} transitions")
