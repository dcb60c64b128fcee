"""Requests and releases: rule 1 when a request comes, rule 2 (children unwind, deepest first,
unless their motion fits the new parent clip) before a queued request is planned, a part's
wait for its graph's way bounded by a blend-in, and siblings asked together (``siblings``)."""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence

import numpy as np

from mlmg.errors import RequestError
from mlmg.graph.plausibility import MEASURE_WORDS
from mlmg.runtime.blend import source_weights
from mlmg.runtime.controller import modes, siblings
from mlmg.runtime.controller.outcome import Answer, RequestOutcome
from mlmg.runtime.controller.planning import LOOP_LOOKAHEAD, adopt
from mlmg.runtime.controller.state import State
from mlmg.runtime.controller.track import Mode, Pending, Track
from mlmg.runtime.search import Plan

MAX_FADE_IN_WINDOWS = 3.0  # the longest blend-in, in windows


def request(state: State, li: int, clips: Sequence[int]) -> RequestOutcome:
    """Queue ``clips`` (indices) for layer ``li``, or refuse them with the reason."""
    usable = _usable(state, li, clips)
    if isinstance(usable, RequestOutcome):
        return usable
    return _queue(state, li, _fitting(state, li, usable))


def request_together(state: State, asks: Mapping[int, Sequence[int]]) -> dict[int, RequestOutcome]:
    """Queue each layer's clips in this frame, as :func:`request` would, but with the clips of the
    layers that are not refused chosen together (``siblings.choose``; with ``child_choice`` "path"
    each keeps its own). The layers must be parts side by side: a RequestError if one holds
    another or two share joints."""
    layers = list(asks)
    for one, other in itertools.combinations(layers, 2):
        _apart(state, one, other)
    out: dict[int, RequestOutcome] = {}
    usable: dict[int, np.ndarray] = {}
    for li in layers:
        found = _usable(state, li, asks[li])
        if isinstance(found, RequestOutcome):
            out[li] = found
        else:
            usable[li] = found
    if len(usable) > 1 and state.settings.child_choice == "oms":
        chosen = siblings.choose(state, usable)
    else:
        chosen = {li: _fitting(state, li, u) for li, u in usable.items()}
    for li, clips in chosen.items():
        out[li] = _queue(state, li, clips)
    return {li: out[li] for li in layers}


def _apart(state: State, one: int, other: int) -> None:
    graph = state.graph
    a, b = graph.layers[one], graph.layers[other]
    if graph.tree.is_below(one, other) or graph.tree.is_below(other, one):
        raise RequestError(f"layers asked together must be parts side by side: {a.name} and {b.name} nest")
    if graph.shared_joints(one, other).size:
        raise RequestError(f"layers asked together must be parts side by side: {a.name} and {b.name} share joints")


def _usable(state: State, li: int, clips: Sequence[int]) -> np.ndarray | RequestOutcome:
    """The clips of a request that layer ``li``'s graph has, or its refusal (none of them; rule 1)."""
    graph = state.graph
    targets = np.array(sorted(set(clips)), dtype=np.int64)
    lg = graph.layers[li]
    present = lg.graph.clips_present()
    usable = targets[np.isin(targets, present)]
    if usable.size == 0:
        names = ", ".join(state.clip_names[c] for c in targets)
        return _refuse(state, li, f"{names}: not in the {lg.name} graph")
    if li != state.root:
        parent_clip = state.effective(lg.parent)[0]
        if parent_clip not in present:
            return _refuse(
                state,
                li,
                f"rule 1: the {graph.layers[lg.parent].name} motion "
                f"{state.clip_names[parent_clip]!r} is not in the {lg.name} graph",
            )
        usable = plausible(state, li, usable, log=True)
    return usable


def _queue(state: State, li: int, usable: np.ndarray) -> RequestOutcome:
    """Make ``usable`` layer ``li``'s waiting request (replacing one that waits)."""
    track = state.tracks[li]
    _settle(track, Answer.WITHDRAWN, "replaced by a later request")
    outcome = RequestOutcome(Answer.QUEUED)
    track.pending = Pending(usable, state.time, outcome)
    state.log(li, "request", ", ".join(state.clip_names[c] for c in usable))
    return outcome


def plausible(state: State, li: int, usable: np.ndarray, *, log: bool = False) -> np.ndarray:
    """A part's candidates less those the build flagged over the clip its parent is heading for
    (``graph/plausibility.py``); when every one is flagged, the least bad, with an "implausible"
    event saying so (``log``)."""
    table = state.graph.layers[li].plausibility
    if table is None or not state.settings.avoid_implausible or usable.size == 0:
        return usable
    parent = state.destination(state.graph.layers[li].parent)
    badness = table.badness(parent, usable)
    if (badness <= 1.0).any():
        return usable[badness <= 1.0]
    least = int(usable[np.argmin(badness)])
    if log:
        measure, depth = table.worst_measure(parent, least)
        state.log(li, "implausible", f"every candidate is flagged over {state.clip_names[parent]}; "
                  f"{state.clip_names[least]} the least ({MEASURE_WORDS[measure]}, {depth:.1f} deep)")
    return np.array([least])


def _fitting(state: State, li: int, usable: np.ndarray) -> np.ndarray:
    """A part's candidates for a request: with ``child_choice`` "oms" (thesis 5.2) the one that
    fits the parent's motion (where it is heading) best, ties broken by the global path from here;
    the root's are all its candidates."""
    if li == state.root or usable.size <= 1 or state.settings.child_choice != "oms":
        return usable
    lg = state.graph.layers[li]
    fit = lg.oms[state.destination(lg.parent), usable]
    tied = usable[fit <= fit.min() + 1e-9]
    here = state.effective(li)[0]
    return tied[np.argsort(lg.level.dist[here, tied], kind="stable")[:1]]


def early_fits(state: State, li: int, clips: Sequence[int]) -> bool:
    """Would part ``li``'s request for ``clips``, sent now while its parent is still on its way
    (``early_children``), take a way no rougher than from where the parent will arrive? The mean
    RMS of the two plans' transitions decides: from the clip the part shows now, and from the
    parent's landing in its target (at the end of its plan, or of the blend it is in). A part
    whose early way is rougher waits for the parent; so does one with no way now. One whose
    parent is there, or lands in a clip the part's graph lacks (rule 1 would refuse it then),
    goes now. (Letting a part go whenever its parent was in its last blend answered sooner, but
    made the 2-layer RMS on a 29-clip library 3 % higher than waiting; this way it is 0.4 % at
    most, and lower on the sample.)"""
    parent = state.owner(state.parents[li])
    table = state.graph.layers[parent.layer].graph.transitions
    if parent.plan:
        last, late = parent.plan[-1], 0  # the last transition's blend ends where its window does
    elif parent.blend is not None:
        last, late = parent.blend.edge, parent.blend.offset + parent.blend.frames - state.window
    else:
        return True
    lg = state.graph.layers[li]
    present = lg.graph.clips_present()
    landing = int(table.dst_clip[last])
    usable = np.array(sorted(set(clips)), dtype=np.int64)
    usable = usable[np.isin(usable, present)]
    if landing not in present or usable.size == 0:
        return True
    targets = _fitting(state, li, plausible(state, li, usable))
    search = state.searches[li]
    now = search.plan(*state.effective(li), targets)
    if now is None:
        return False
    later = search.plan(landing, float(table.dst_frame[last] + state.window + late), targets)
    if later is None:
        return True
    rms = lg.graph.transitions.rms

    def roughness(plan: Plan) -> float:
        return float(np.mean(rms[list(plan.transitions)])) if plan.transitions else 0.0

    return roughness(now) <= roughness(later)


def release(state: State, li: int) -> RequestOutcome:
    """Hand layer ``li`` (and its active children) back to its parent."""
    if li == state.root:
        return RequestOutcome.refuse("the root layer cannot be released")
    track = state.tracks[li]
    _settle(track, Answer.WITHDRAWN, "released")
    if track.mode in (Mode.PLAY, Mode.FADE_IN):
        for child in state.graph.tree.children[li]:
            release(state, child)
    if track.mode is Mode.PLAY:
        modes.hand_back(state, track)
    elif track.mode is Mode.FADE_IN:  # blends back out from about where the blend in has got to
        own = 1.0 - source_weights(track.fade_frames)[min(track.fade_t, track.fade_frames - 1)]
        modes.start_fade(state, track, "released while blending in", event="fade-out")
        track.fade_t = int(np.argmin(np.abs(source_weights(state.window) - own)))
    return RequestOutcome(Answer.ACCEPTED)


def handle_pending(state: State, li: int) -> None:
    """Move a queued request on: unwind the children it needs back (rule 2), take over from the
    parent, plan; blend a part in at once when its graph's way would take longer than
    ``fade_in_seconds``; refuse it when no path has come within the timeout."""
    track = state.tracks[li]
    pending = track.pending
    if pending is None or track.blend is not None or track.mode is Mode.FADE_IN:
        return
    clip, frame = state.effective(li)
    # already there, and staying (a part that follows a parent on its way elsewhere is not: with
    # early_children it may ask while the parent passes through a clip it wants): nothing unwinds
    if clip in pending.targets and state.destination(li) == clip:
        if track.mode is Mode.PLAY:
            track.home, track.arrived, track.homes = clip, True, tuple(int(c) for c in pending.targets)
        _settle(track, Answer.ACCEPTED)
        state.log(li, "arrive", "already playing it")
        return
    below = state.graph.tree.descendants[li]
    busy = [c for c in below if state.tracks[c].mode is not Mode.FOLLOW]
    if busy and state.settings.keep_compatible and pending.targets.size > 1:
        # settle on the target first: whether a child may stay depends on which clip it is
        plan = state.searches[li].plan(track.clip, track.frame, pending.targets)
        if plan is not None:
            pending.targets = np.array([plan.target_clip])
    if busy:
        _unwind(state, busy, pending.targets)
        if any(state.tracks[c].mode is not Mode.FOLLOW for c in below if c not in state.kept):
            return
    following = li != state.root and track.mode is Mode.FOLLOW
    if following:
        modes.take_over(state, track, clip, frame)
    plan = state.searches[li].plan(track.clip, track.frame, pending.targets)
    bound = state.settings.fade_in_seconds  # inf: off
    if following and bound < np.inf and (plan is None or plan.arrival > bound):
        _fade_in(state, track, pending, plan)
        return
    if plan is None:
        if state.time - pending.since > state.settings.request_timeout:
            reason = "no path to the target in time"
            state.log(li, "refused", reason)
            _settle(track, Answer.REFUSED, reason)
        return
    adopt(state, track, plan, pending.targets)
    _settle(track, Answer.ACCEPTED)


def _fade_in(state: State, track: Track, pending: Pending, plan: Plan | None) -> None:
    """A part that would wait longer than ``fade_in_seconds`` for its graph's way to the target
    blends in from its parent's motion at once: into the target's frame whose window is closest to
    what the parent shows, among those with at least a loop's lookahead of the graph after them."""
    li, k = track.layer, state.window
    target = int(plan.target_clip) if plan is not None else int(pending.targets[0])
    g = state.graph.layers[li].graph
    nodes = g.node_frame[g.node_clip == target]
    n_frames = state.graph.clips[target].n_frames
    last = state.features.last_node_frame(li, target) - LOOP_LOOKAHEAD * state.fps
    frames = nodes[(nodes + k <= n_frames) & (nodes <= last)]
    frames = frames if frames.size else nodes[:1]
    start = min(int(track.frame), state.graph.clips[track.clip].n_frames - k)
    rms = state.features.window_rms(li, track.clip, start, target, frames, k)
    best = int(np.argmin(rms))
    frame = int(frames[best])
    # as gentle as a transition at the threshold: longer as the gap is larger, up to 3 windows
    length = round(k * float(np.clip(rms[best] / state.graph.layers[li].threshold, 1.0, MAX_FADE_IN_WINDOWS)))
    way = "no way" if plan is None else f"the way there takes {plan.arrival:.2f} s"
    why = f"into {state.clip_names[target]} frame {frame}, rms {rms[best]:.2f}, over {length} frames ({way})"
    modes.start_fade_in(state, track, target, frame, length, why)
    track.homes = tuple(int(c) for c in pending.targets)
    _settle(track, Answer.ACCEPTED)


def _unwind(state: State, busy: list[int], targets: np.ndarray) -> None:
    """Rule 2: the active layers below return, deepest first (or stay if they fit)."""
    graph, tracks = state.graph, state.tracks
    kept = set()
    if state.settings.keep_compatible:
        for c in busy:
            if tracks[c].mode is not Mode.PLAY:  # already handed back: it finishes returning first
                continue
            lg = graph.layers[c]
            own = tracks[c].clip
            parent_now = state.effective(lg.parent)[0]
            fit_now = lg.oms[own, parent_now]
            fits = lg.oms[own, targets] <= state.settings.keep_oms_bound * fit_now
            if lg.plausibility is not None and state.settings.avoid_implausible:  # and looks right over them
                fits &= lg.plausibility.badness(targets, own) <= 1.0
            if np.all(np.isin(targets, lg.graph.clips_present())) and np.all(fits):
                kept.add(c)
    state.kept = frozenset(kept)
    depth = graph.tree.depth
    deepest = max(int(depth[c]) for c in busy if c not in kept) if set(busy) - kept else None
    for c in busy:
        if c in kept or int(depth[c]) != deepest:
            continue
        child = tracks[c]
        if child.mode is Mode.PLAY:
            _settle(child, Answer.WITHDRAWN, "rule 2: its parent changes motion, so it returns first")
            modes.hand_back(state, child, "rule 2")


def _refuse(state: State, li: int, reason: str) -> RequestOutcome:
    state.log(li, "refused", reason)
    return RequestOutcome.refuse(reason)


def _settle(track: Track, answer: Answer, reason: str = "") -> None:
    """Give a queued request its final answer and take it off the track."""
    if track.pending is not None:
        track.pending.outcome.answer, track.pending.outcome.reason = answer, reason
        track.pending = None
