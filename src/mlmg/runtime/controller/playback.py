"""Advancing one active track by a frame: its clip, its blends, its loop, its way back."""

from __future__ import annotations

import numpy as np

from mlmg.motion.alignment import IDENTITY, compose
from mlmg.runtime.controller import modes, requests
from mlmg.runtime.controller.planning import LOOP_LOOKAHEAD, plan_loop
from mlmg.runtime.controller.state import State
from mlmg.runtime.controller.sync import steer_back
from mlmg.runtime.controller.track import Blend, Mode, Track
from mlmg.runtime.pose_jit import align_root_frames
from mlmg.runtime.splice import timing_rate


def step(state: State) -> None:
    """One frame of decisions for every track: queued requests (children settle before their
    parents decide), then each active track plays on."""
    for li in reversed(state.order):
        requests.handle_pending(state, li)
    for li in state.order:
        track = state.tracks[li]
        if track.mode is not Mode.FOLLOW:
            advance(state, track)
    state.n_steps += 1


def advance(state: State, track: Track) -> None:
    """One frame of an active track."""
    li = track.layer
    settings = state.settings
    if track.blend is not None:
        _advance_blend(state, track)
        return
    if track.mode in (Mode.FADE, Mode.FADE_IN):
        track.fade_t += 1
        track.frame = min(track.frame + 1, state.graph.clips[track.clip].n_frames - 1)
        if track.fade_t >= (state.window if track.mode is Mode.FADE else track.fade_frames):
            if track.mode is Mode.FADE:
                modes.follow(state, track, "blended into the parent")
            else:
                modes.faded_in(state, track)
        return
    if track.mode in (Mode.RETURN, Mode.SYNC):
        if state.time - track.homing.since > settings.return_seconds:
            modes.start_fade(state, track, f"not back within {settings.return_seconds:g} s")
            return
        if not steer_back(state, track):
            return
    rhythms = state.features.rhythms
    if track.mode is Mode.PLAY and li != state.root and settings.splice_timing:
        parent_clip = state.effective(state.parents[li])[0]
        track.rate = timing_rate(rhythms[track.clip], rhythms[parent_clip], settings.min_rate, settings.max_rate)
    table = state.graph.layers[li].graph.transitions
    last = state.features.last_node_frame(li, track.clip)
    if track.plan and int(table.src_clip[track.plan[0]]) != track.clip:
        track.plan = []  # stale (we were moved): plan again
    if not track.plan and track.frame + track.rate >= last - LOOP_LOOKAHEAD * state.fps:
        # nearing the end of the clip's part of the graph (plan before stepping past it)
        if track.mode is not Mode.PLAY:  # returning or synchronizing and out of clip: blend back now
            if track.frame + track.rate > last:
                modes.start_fade(state, track, "ran out of frames while returning")
                return
        else:
            plan_loop(state, track)
            if track.mode is not Mode.PLAY:
                return
    shown = track.frame
    track.frame += track.rate
    if track.plan:
        src, shift = int(table.src_frame[track.plan[0]]), state.head_shift(track)
        if track.frame >= src + shift:  # the transition starts (early or with its lead, if it may)
            early = state.early_shift(track) < 0
            offset = min(0, max(shift, int(np.floor(track.frame)) - src))
            track.frame = float(src + offset)
            # a blend's first frame is the frame it leaves from; a plan made on that very frame
            # finds it on screen already: skip it (showing it twice freezes the body a frame)
            e, track.plan = track.plan[0], track.plan[1:]
            _start_blend(state, track, e, offset, skip=int(src + offset <= shown), early=early)


def _start_blend(state: State, track: Track, e: int, offset: int = 0, skip: int = 0, early: bool = False) -> None:
    """Start transition ``e`` ``offset`` (<= 0) frames before its stored frames: an early start
    (``early``: the window slid back within its basin, one window long) or the lead of a blend
    that lasts longer than a window (blend_length: it ends where the window ends)."""
    li = track.layer
    t = state.graph.layers[li].graph.transitions
    frames = state.window if early else state.window - offset
    rms = state.features.basins.rms(li, e, offset) if early else float(t.rms[e])
    rot, trans = state.transition_frames.get(li, e, offset, frames)
    if li == state.root and track.align != IDENTITY:
        rot, trans = align_root_frames(state.graph.skeleton, rot, trans, *track.align, state.graph.aligned_joints)
    track.blend = Blend(rot, trans, e, offset=offset, frames=frames)
    track.blend_t = skip
    track.rate = 1.0
    state.taken.append((state.n_steps - skip, li, e))  # when its first frame showed
    state.taken_rms.append(rms)
    state.taken_frames.append(frames)
    to = int(t.dst_clip[e])
    ahead = f", {-offset} frames early" if early and offset else ""
    longer = f", blended over {frames} frames" if frames > state.window else ""
    detail = f"to {state.clip_names[to]} frame {int(t.dst_frame[e]) + offset + frames}, rms {rms:.2f}{ahead}{longer}"
    state.log(li, "transition", detail, to=to, blend_frames=frames - skip)


def _advance_blend(state: State, track: Track) -> None:
    blend = track.blend
    assert blend is not None
    track.blend_t += 1
    if track.blend_t < blend.frames:
        return
    li, e = track.layer, blend.edge
    t = state.graph.layers[li].graph.transitions
    if li == state.root:
        track.align = compose(track.align, (t.theta[e], t.x0[e], t.z0[e]))
    track.clip, track.frame = int(t.dst_clip[e]), float(t.dst_frame[e] + blend.offset + blend.frames)
    track.blend = None
    if not track.plan and track.mode is Mode.PLAY and track.clip == track.home and not track.arrived:
        track.arrived = True
        state.log(li, "arrive")
