"""Committing a track to a plan: one answering a request, or the way on from a clip that ends."""

from __future__ import annotations

import numpy as np

from mlmg.errors import RequestError
from mlmg.runtime.controller import modes
from mlmg.runtime.controller.state import State
from mlmg.runtime.controller.track import Track
from mlmg.runtime.search import Plan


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
    """Commit to the cleanest way on from this clip, back home (the clip is ending, or a child
    needs to know where its parent will be); a child with no way on fades into its parent."""
    li = track.layer
    search = state.searches[li]
    plan = search.plan(track.clip, track.frame, np.array([track.home]), leave=True, smooth=True)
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
