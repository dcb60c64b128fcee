"""The composed pose: each joint from the deepest active layer that owns it, a part's root
re-oriented to keep its posture relative to the body's heading (the splice), fades blended in."""

from __future__ import annotations

import numpy as np

from mlmg.motion import quat
from mlmg.motion.alignment import IDENTITY
from mlmg.runtime.blend import align_root, source_weights
from mlmg.runtime.controller.state import State
from mlmg.runtime.controller.track import Mode, Track
from mlmg.runtime.footlock import HOLD_SHARE
from mlmg.runtime.splice import posture_rotation


def pose(state: State) -> tuple[np.ndarray, np.ndarray]:
    """The current local rotations (J, 4) and translations (J, 3) of the whole body."""
    rot, trans = track_pose(state, state.tracks[state.root])
    rot, trans = rot.copy(), trans.copy()
    for li in state.order:
        track = state.tracks[li]
        if li == state.root or track.mode is Mode.FOLLOW:
            continue
        joints = state.features.layers[li].joints
        r, t = track_pose(state, track)
        if state.settings.splice_posture:
            r = splice_posture(state, track, rot, r)
        if track.mode in (Mode.FADE, Mode.FADE_IN):
            w = source_weights(state.window)[min(track.fade_t, state.window - 1)]
            if track.mode is Mode.FADE_IN:  # the own share rises over the blend-in's frames
                w = 1.0 - source_weights(track.fade_frames)[min(track.fade_t, track.fade_frames - 1)]
            r = quat.slerp(rot[joints], r[joints], w)
            t = trans[joints] + (t[joints] - trans[joints]) * w
            rot[joints], trans[joints] = r, t
        else:
            rot[joints], trans[joints] = r[joints], t[joints]
    return rot, trans


def foot_contacts(state: State) -> tuple[np.ndarray, np.ndarray]:
    """Which legs the whole-body motion has planted now: the clip being played (twice), or during
    a blend the side that dominates the frame shown, then the other side while it weighs at least
    ``HOLD_SHARE`` of the frame (the shown side's again once it weighs less)."""
    body = state.tracks[state.root]
    feet = state.graph.feet
    if body.blend is None:
        shown = feet.contact(body.clip, int(body.frame))
        return shown, shown
    t, e = body.blend_t + body.blend.offset, body.blend.edge
    table = state.graph.layers[state.root].graph.transitions
    src = feet.contact(int(table.src_clip[e]), int(table.src_frame[e]) + t)
    dst = feet.contact(int(table.dst_clip[e]), int(table.dst_frame[e]) + t)
    share = _source_share(state, body.blend_t, body.blend.frames)
    shown, other = (src, dst) if share >= 0.5 else (dst, src)
    return shown, other if min(share, 1.0 - share) >= HOLD_SHARE else shown


def _source_share(state: State, t: int, frames: int) -> float:
    """How much of frame ``t`` of a blend of ``frames`` is the source's (inertialization shows
    the destination)."""
    if state.settings.blending == "inertialize":
        return 1.0 if t == 0 else 0.0
    return float(source_weights(frames)[t])


def body_heading(state: State) -> float:
    """The whole body's smoothed heading (radians) in the output's frame, also inside a blend:
    the source's and the aligned destination's headings mixed like the blend mixes the poses."""
    clips, rhythms = state.graph.clips, state.features.rhythms
    body = state.tracks[state.root]

    def heading(clip: int, frame: float) -> float:
        return float(rhythms[clip].heading[min(max(int(frame), 0), clips[clip].n_frames - 1)])

    if body.blend is None:
        return heading(body.clip, body.frame) + body.align[0]
    t, e, at = body.blend_t, body.blend.edge, body.blend_t + body.blend.offset
    table = state.graph.layers[state.root].graph.transitions
    src = heading(int(table.src_clip[e]), table.src_frame[e] + at)
    dst = heading(int(table.dst_clip[e]), table.dst_frame[e] + at) + float(table.theta[e])
    dst += np.round((src - dst) / (2 * np.pi)) * 2 * np.pi  # the short way round
    w = _source_share(state, t, body.blend.frames)
    return w * src + (1.0 - w) * dst + body.align[0]


def track_pose(state: State, track: Track) -> tuple[np.ndarray, np.ndarray]:
    """What one track plays now: its blend's frame, or its clip at a fractional frame."""
    if track.blend is not None:
        return track.blend.rotations[track.blend_t], track.blend.translations[track.blend_t]
    clip = state.graph.clips[track.clip]
    f = min(track.frame, clip.n_frames - 1)
    lo = int(np.floor(f))
    if f - lo < 1e-6 or lo + 1 >= clip.n_frames:
        rot, trans = clip.rotations[lo], clip.translations[lo]
    else:
        w = f - lo
        rot = quat.slerp(clip.rotations[lo], clip.rotations[lo + 1], np.float64(w))
        trans = clip.translations[lo] * (1 - w) + clip.translations[lo + 1] * w
    if track.layer == state.root and track.align != IDENTITY:
        r, t = align_root(state.graph.skeleton, rot[None], trans[None], *track.align, state.graph.aligned_joints)
        return r[0], t[0]
    return rot, trans


def splice_posture(state: State, track: Track, composed: np.ndarray, own: np.ndarray) -> np.ndarray:
    """``own`` with the layer root re-oriented to keep its posture relative to the body's heading."""
    rig = state.features.layers[track.layer]
    root_joint, chain = rig.root_joint, rig.attach_chain
    attach_world = composed[chain[0]]
    for j in chain[1:]:
        attach_world = quat.multiply(attach_world, composed[j])
    clips, rhythms = state.graph.clips, state.features.rhythms
    heading = body_heading(state)

    def corrected(clip: int, frame: float) -> np.ndarray:
        f = min(max(int(frame), 0), clips[clip].n_frames - 1)
        return posture_rotation(rhythms[clip], f, root_joint, attach_world, heading)

    own = own.copy()
    if track.blend is None:
        own[root_joint] = corrected(track.clip, track.frame)
    else:  # blend the corrected orientations, so the correction never jumps at a blend's ends
        t, e, at = track.blend_t, track.blend.edge, track.blend_t + track.blend.offset
        table = state.graph.layers[track.layer].graph.transitions
        src = corrected(int(table.src_clip[e]), table.src_frame[e] + at)
        dst = corrected(int(table.dst_clip[e]), table.dst_frame[e] + at)
        own[root_joint] = quat.slerp(src, dst, np.float64(1.0 - source_weights(track.blend.frames)[t]))
    return own
