"""Rule 2's synchronization: a returning layer steers back to its parent's clip, then meets its
frame by time-warp within the rate bounds (or a hop within the clip, or, as soon as the two
motions are as close as a transition must be, a blend)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from mlmg.runtime.controller import modes
from mlmg.runtime.controller.planning import plan_loop
from mlmg.runtime.controller.state import State
from mlmg.runtime.controller.track import Mode, Track
from mlmg.runtime.search import Landings, Plan

MISSED_SYNC_SECONDS = 5.0  # what a return landing costs when the parent will have left by then
MAX_SYNC_HOPS = 2  # hops within the parent's clip before the time-warp has to do


def steer_back(state: State, track: Track) -> bool:
    """Rule 2 for a returning layer: head for the parent's clip, then match its frame.

    Returns False when the track must not play on this step (it was released or faded)."""
    li = track.layer
    settings = state.settings
    parent_clip, parent_frame = state.effective(state.parents[li])
    if settings.sync_blend and track.blend is None and matches_parent(state, track, parent_clip, parent_frame):
        modes.start_fade(state, track, "matched the parent's motion", event="sync-blend")
        return False
    if track.clip != parent_clip:
        if track.mode is Mode.SYNC:
            modes.resume_return(track)
        table = state.graph.layers[li].graph.transitions
        planned_to = table.dst_clip[track.plan[-1]] if track.plan else -1
        if planned_to != parent_clip:
            plan = state.searches[li].plan(
                track.clip, track.frame, np.array([parent_clip]), landing_penalty=sync_penalty(state, track)
            )
            if plan is None:
                modes.start_fade(state, track, "no path back")
                return False
            track.plan = list(plan.transitions)
        return True
    if track.mode is Mode.RETURN and track.plan:
        return True  # a hop within the parent's clip is under way
    if track.mode is Mode.RETURN:
        modes.start_sync(state, track, parent_frame - track.frame)
    gap = parent_frame - track.frame
    if abs(gap) < 0.5:
        modes.follow(state, track, "synchronized")
        return False
    homing = track.homing
    left = settings.return_seconds - (state.time - homing.since)
    warp = float(settings.warp_frames(gap))
    jumped = homing.expected_parent_frame >= 0 and abs(parent_frame - homing.expected_parent_frame) > 1.5
    homing.expected_parent_frame = parent_frame + 1.0
    if (warp / state.fps > left and homing.hops < MAX_SYNC_HOPS) or jumped:
        # too far to warp in time (or the parent just jumped): hop within the clip instead
        penalty = sync_penalty(state, track)
        plan = state.searches[li].plan(
            track.clip, track.frame, np.array([parent_clip]), leave=True, landing_penalty=penalty
        )
        hop_meets = plan is not None and bool(plan.transitions) and _meets(state, li, plan, penalty)
        if settings.sync_blend and not hop_meets and not _warp_meets(state, track, gap):
            # neither a hop nor the time-warp meets the parent before it leaves its clip: what
            # waiting would end in (a blend after return_seconds), now
            modes.start_fade(state, track, "cannot meet the parent before it leaves its clip")
            return False
        if plan is not None and plan.transitions:
            modes.resume_return(track, hop=plan.transitions)
            return True
    # close the gap as fast as the rate bounds allow, without overshooting
    track.rate = float(np.clip(1.0 + gap, settings.min_rate, settings.max_rate))
    return True


def _parent_course(state: State, child: Track) -> tuple[float, int]:
    """The parent's frame now and the frame at which it leaves its clip (its way on committed
    now if it had none, so its future is known)."""
    parent = state.owner(state.parents[child.layer])
    if parent.mode is Mode.PLAY and not parent.plan and parent.blend is None:
        plan_loop(state, parent)
    leaves = state.features.last_node_frame(parent.layer, parent.clip)
    if parent.plan:
        table = state.graph.layers[parent.layer].graph.transitions
        leaves = int(table.src_frame[parent.plan[0]]) + state.head_shift(parent)
    return parent.frame, leaves


def _warp_meets(state: State, track: Track, gap: float) -> bool:
    """Does time-warp close ``gap`` frames before the parent leaves its clip?"""
    parent_frame, leaves = _parent_course(state, track)
    warp = float(state.settings.warp_frames(gap))
    return np.isfinite(warp) and parent_frame + warp <= leaves


def _meets(state: State, li: int, plan: Plan, penalty: Callable[[Landings], np.ndarray]) -> bool:
    """Does the return ``plan`` land where it can meet the parent (``penalty`` below a miss)?"""
    return bool(penalty(state.searches[li].landing(plan))[0] < MISSED_SYNC_SECONDS)


def sync_penalty(state: State, child: Track) -> Callable[[Landings], np.ndarray]:
    """Seconds of time-warp a landing in the parent's clip would need to meet the parent, which
    plays on meanwhile; landings that meet it after it leaves its clip, or never (time-warp off
    in that direction), count as misses."""
    parent_frame, leaves = _parent_course(state, child)
    fps, warp_frames = state.fps, state.settings.warp_frames

    def penalty(landings: Landings) -> np.ndarray:
        there = parent_frame + landings.arrival * fps
        warp = warp_frames(there - landings.frame)
        reachable = np.isfinite(warp)
        missed = ~reachable | (there + warp > leaves)
        return np.where(reachable, warp, 0.0) / fps + np.where(missed, MISSED_SYNC_SECONDS, 0.0)

    return penalty


def matches_parent(state: State, track: Track, parent_clip: int, parent_frame: float) -> bool:
    """Could a transition join the returning layer to its parent right now? The windowed
    distance between the two (the layer's point cloud, in its own frame, over the next k
    frames) is under the layer's threshold: then blending in is as good as any transition of
    the graph, and far quicker than reaching the parent's exact frame by time-warping."""
    li, k = track.layer, state.window
    mine, theirs = int(track.frame), int(parent_frame)
    if track.clip == parent_clip and abs(mine - theirs) < 1:
        return False  # already together: the time-warp finishes it
    features = state.features
    if mine + k > features.clips[track.clip].n_frames or theirs + k > features.clips[parent_clip].n_frames:
        return False
    rms = features.window_rms(li, track.clip, mine, parent_clip, np.array([theirs]), k)[0]
    return float(rms) <= state.graph.layers[li].threshold
