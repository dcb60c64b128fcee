"""The flat inner loop: one numba pass steps many characters (rows) a frame and composes their
poses, on the flat tables of ``tables`` (``KernelTables``, ``FootTables``) and the characters'
rows (``rows.Rows``: their tracks, in place).

A row's step runs here when every track of it only plays on (a clip, a blend, a fade): no
request waiting, no way back to find, no transition to start, no clip end to plan for, nothing
to log. Such a step is decided on a copy of the row and kept only if it stays quiet to the end;
otherwise the row is left as it was and reported, and the Python code of ``playback`` makes the
step (the same code every step ran before). The composition mirrors ``compose.pose`` (the
numpy reference): each joint from the deepest active layer, the splice of a part's root, fades,
then :func:`finish_pose`, the one place where a post-process of the final pose runs (foot
locking).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numba import njit

from mlmg.motion.quat_jit import about_y, qmul, slerp
from mlmg.runtime.footlock import HOLD_SHARE, STATE_FIELDS, lock_step
from mlmg.runtime.pose_jit import align_root_pose, follow_helpers

if TYPE_CHECKING:
    from mlmg.runtime.controller.tables import GraphTables

# the columns of a track in its character's row of Rows.tracks (float64; integers are held
# exactly); track.Track names them for the Python code. Here, not in track.py, because numba
# checks only a kernel's own file for changes: a new column is a name here and a Column in Track
MODE, CLIP, FRAME, RATE, THETA, X0, Z0, EDGE, BT, FADE_T, HOME, ARRIVED, PLAN_LEN, PLAN_HEAD, PENDING = range(15)
BOFF, HOFF = 15, 16  # the blend's offset from its stored frames; how early the next transition may start
FADE_LEN = 17  # how many frames a blend-in lasts
BLEN = 18  # how many frames the transition under way blends (blend_length)
N_FIELDS = 19
# Mode codes (track.Mode in this order)
FOLLOW, PLAY, RETURN, SYNC, FADE, FADE_IN = range(6)
# flags[] and params[] of a batch: its settings and the graph's constants
F_ROOT, F_WINDOW, F_SPLICE_TIMING, F_SPLICE_POSTURE, F_INERTIALIZE, F_FOOT_LOCK = range(6)
P_FPS, P_LOOKAHEAD, P_MIN_RATE, P_MAX_RATE = range(4)


# --- the kernels' arguments, by name ---------------------------------------------------------
# Here, not beside the code that fills them: numba checks only a kernel's own file for changes, and
# a field moved in a NamedTuple defined elsewhere would leave its cached kernels reading the old
# places. step_rows takes them as plain tuples and names them on entry: numba types a NamedTuple
# argument at about twice a tuple's cost, every call.


class PerRow:
    """The shape of one row of a ``Rows`` array: graph sizes (names of ``GraphTables``
    attributes) or numbers, and its dtype."""

    def __init__(self, *shape: int | str, dtype: type = np.float64):
        self.shape, self.dtype = shape, dtype

    def of(self, tables: GraphTables, rows: int) -> np.ndarray:
        """Zeros for ``rows`` rows on ``tables``' graph."""
        sizes = [size if isinstance(size, int) else int(getattr(tables, size)) for size in self.shape]
        return np.zeros((rows, *sizes), dtype=self.dtype)


class Rows(NamedTuple):
    """The characters' arrays, row i being character i's. A field's default is not a value but the
    shape of its row (``allocate`` reads them); every field is always given."""

    tracks: np.ndarray = PerRow("n_layers", N_FIELDS)  # each layer's (kernels' columns)
    steps: np.ndarray = PerRow(dtype=np.int64)  # frames stepped
    played: np.ndarray = PerRow("n_clips", dtype=np.int64)  # whole-body frames per clip
    foot_state: np.ndarray = PerRow("n_legs", STATE_FIELDS)  # the foot lock's
    # the frames of the blend each layer is in, side by side (tables.slot_offset); Track.blend writes them
    slot_rot: np.ndarray = PerRow("longest_blend", "slot_width", 4)
    slot_trans: np.ndarray = PerRow("longest_blend", "slot_width", 3)
    out_rot: np.ndarray = PerRow("n_joints", 4)  # the pose shown (feet locked)
    out_trans: np.ndarray = PerRow("n_joints", 3)


class Scratch(NamedTuple):
    """The kernels' working space, shared by the rows of a batch (one is stepped at a time)."""

    work: np.ndarray  # (layers, N_FIELDS): a row's tracks while their step is decided
    rot: np.ndarray  # (J, 4), (J, 3): a part's own pose before it is laid over the body's
    trans: np.ndarray
    contact: np.ndarray  # (2, legs) bool: the feet the shown side, then the other side, has planted
    wq: np.ndarray  # (depth, 4), (depth, 3): a leg's chain in world space (footlock.lock_step)
    wp: np.ndarray


class KernelTables(NamedTuple):
    """What the stepping kernels read of a graph, by name. ``heading``, ``root_world`` and
    ``period`` are written per clip by :meth:`GraphTables.fill`; the transition columns are a
    tuple of arrays, indexed by layer, then by the layer's transition."""

    clip_start: np.ndarray  # (clips + 1,) int64: each clip's first row in the frame tables, then their length
    clip_rot: np.ndarray  # (frames, J, 4): every clip's local rotations, end to end
    clip_trans: np.ndarray  # (frames, J, 3)
    heading: np.ndarray  # (frames,): the body's smoothed heading (ClipRhythm)
    root_world: np.ndarray  # (frames, layers, 4): each layer's root joint's world rotation
    period: np.ndarray  # (clips,): each clip's gait period in frames (nan: none)
    last_node: np.ndarray  # (layers, clips) int64: the frame of each clip's last node in each layer's graph
    src_clip: tuple[np.ndarray, ...]  # per layer, per transition (int32)
    src_frame: tuple[np.ndarray, ...]
    dst_clip: tuple[np.ndarray, ...]
    dst_frame: tuple[np.ndarray, ...]
    theta: tuple[np.ndarray, ...]  # per layer, per transition: its alignment (float64)
    x0: tuple[np.ndarray, ...]
    z0: tuple[np.ndarray, ...]
    layer_joints: np.ndarray  # (layers, widest) int64: each layer's joints, the first layer_size[li] of a row
    layer_size: np.ndarray  # (layers,) int64
    root_joint: np.ndarray  # (layers,) int64: each layer's root joint
    moved: np.ndarray  # the joints an alignment moves (pose_jit.moved_rows)
    attach_chain: np.ndarray  # (layers, deepest) int64: the skeleton root down to the joint a layer hangs from
    attach_size: np.ndarray  # (layers,) int64
    order: np.ndarray  # (layers,) int64: the layers, parents before children
    parents: np.ndarray  # (layers,) int64: each layer's parent layer
    source_weights: np.ndarray  # (window,): blend.source_weights of one window
    all_joints: np.ndarray  # (J,) int64: 0 .. J - 1, the whole body's joints
    slot_offset: np.ndarray  # (layers,) int64: where each layer's joints begin in a row's blend slot
    follow: np.ndarray  # the helpers kept on their joints (pose_jit.follow_rows)


class FootTables(NamedTuple):
    """What the foot lock of the kernels reads of a graph: the clips' contacts and the legs'
    chains and limits (footlock.FootLock, whose per-character state lives in the batch's rows)."""

    contacts: np.ndarray  # (frames, legs) bool: which feet each frame of the clips has planted
    chains: np.ndarray  # (legs, depth) int64: the root down to each toe
    lengths: np.ndarray  # (legs,) int64
    slots: np.ndarray  # (legs, 3) int64: where hip, knee and ankle are in a chain
    knee_lo: np.ndarray  # (legs,): the knee's range
    knee_hi: np.ndarray
    release: np.ndarray  # (4,): the release's constants (FootLock.release)


@njit(cache=True)
def _effective_clip(work, parents, li):  # noqa: ANN001, ANN202
    while work[li, MODE] == FOLLOW:
        li = parents[li]
    return int(work[li, CLIP])


@njit(cache=True)
def _advance(work, g, flags, params):  # noqa: ANN001, ANN202, C901 - playback.advance for the quiet cases
    """One frame of every active track of a row (in ``work``, in place); False as soon as a
    step needs the Python code (a decision, a search or a log line)."""
    clip_start, period, last_node, order, parents = g.clip_start, g.period, g.last_node, g.order, g.parents
    src_clip, src_frame, dst_clip, dst_frame = g.src_clip, g.src_frame, g.dst_clip, g.dst_frame
    theta, x0, z0 = g.theta, g.x0, g.z0
    root, window = flags[F_ROOT], flags[F_WINDOW]
    n_layers = work.shape[0]
    for li in range(n_layers):
        if work[li, PENDING] != 0.0:
            return False
    for k in range(n_layers):
        li = order[k]
        tr = work[li]
        mode = int(tr[MODE])
        if mode == FOLLOW:
            continue
        clip = int(tr[CLIP])
        if tr[EDGE] >= 0.0:  # a blend under way
            tr[BT] += 1.0
            if tr[BT] < tr[BLEN]:
                continue
            e = int(tr[EDGE])
            if li == root:  # alignment.compose(align, transition's alignment)
                c, s = math.cos(tr[THETA]), math.sin(tr[THETA])
                ti, xi, zi = theta[li][e], x0[li][e], z0[li][e]
                tr[THETA], tr[X0], tr[Z0] = tr[THETA] + ti, c * xi + s * zi + tr[X0], -s * xi + c * zi + tr[Z0]
            tr[CLIP], tr[FRAME], tr[EDGE] = dst_clip[li][e], float(dst_frame[li][e]) + tr[BLEN] + tr[BOFF], -1.0
            if tr[PLAN_LEN] == 0.0 and mode == PLAY and tr[CLIP] == tr[HOME] and tr[ARRIVED] == 0.0:
                return False  # arrives: logged
            continue
        if mode == FADE:
            tr[FADE_T] += 1.0
            tr[FRAME] = min(tr[FRAME] + 1.0, float(clip_start[clip + 1] - clip_start[clip] - 1))
            if tr[FADE_T] >= window:
                return False  # follows again: logged
            continue
        if mode != PLAY:
            return False  # returning or synchronizing: steered every frame
        if li != root and flags[F_SPLICE_TIMING]:  # splice.timing_rate
            child, parent = period[clip], period[_effective_clip(work, parents, parents[li])]
            tr[RATE] = 1.0
            if not (math.isnan(child) or math.isnan(parent)):
                rate = child / parent
                if params[P_MIN_RATE] <= rate <= params[P_MAX_RATE]:
                    tr[RATE] = rate
        has_plan = tr[PLAN_LEN] > 0.0
        head = int(tr[PLAN_HEAD])
        if has_plan and src_clip[li][head] != clip:
            return False  # a stale plan: planned again
        if not has_plan and tr[FRAME] + tr[RATE] >= last_node[li, clip] - params[P_LOOKAHEAD] * params[P_FPS]:
            return False  # the clip's part of the graph ends: its loop is planned
        tr[FRAME] += tr[RATE]
        if has_plan and tr[FRAME] >= src_frame[li][head] + tr[HOFF]:
            return False  # a transition starts: its frames are made and it is logged
    return True


@njit(cache=True, inline="always")
def _copy_joint(src_r, src_t, j, rot, trans):  # noqa: ANN001, ANN202 - joint j of one pose into another
    rot[j, 0], rot[j, 1], rot[j, 2], rot[j, 3] = src_r[j, 0], src_r[j, 1], src_r[j, 2], src_r[j, 3]
    trans[j, 0], trans[j, 1], trans[j, 2] = src_t[j, 0], src_t[j, 1], src_t[j, 2]


@njit(cache=True, inline="always")
def _copy_slot(slot_r, slot_t, offset, joints, n, rot, trans):  # noqa: ANN001, ANN202
    """A layer's blend frame from a row's slot (its ``n`` joints from ``offset``) into a pose."""
    for i in range(n):
        j, at = joints[i], offset + i
        rot[j, 0], rot[j, 1], rot[j, 2], rot[j, 3] = slot_r[at, 0], slot_r[at, 1], slot_r[at, 2], slot_r[at, 3]
        trans[j, 0], trans[j, 1], trans[j, 2] = slot_t[at, 0], slot_t[at, 1], slot_t[at, 2]


@njit(cache=True)
def _sample(clip, frame, joints, n, clip_start, clip_rot, clip_trans, rot, trans):  # noqa: ANN001, ANN202
    """compose.track_pose of a clip."""
    count = clip_start[clip + 1] - clip_start[clip]
    f = min(frame, float(count - 1))
    lo = int(math.floor(f))
    a = clip_start[clip] + lo
    if f - lo < 1e-6 or lo + 1 >= count:
        for i in range(n):
            j = joints[i]
            _copy_joint(clip_rot[a], clip_trans[a], j, rot, trans)
        return
    w = f - lo
    for i in range(n):
        j = joints[i]
        rot[j, 0], rot[j, 1], rot[j, 2], rot[j, 3] = slerp(
            clip_rot[a, j, 0], clip_rot[a, j, 1], clip_rot[a, j, 2], clip_rot[a, j, 3],
            clip_rot[a + 1, j, 0], clip_rot[a + 1, j, 1], clip_rot[a + 1, j, 2], clip_rot[a + 1, j, 3], w,
        )  # fmt: skip
        for d in range(3):
            trans[j, d] = clip_trans[a, j, d] * (1 - w) + clip_trans[a + 1, j, d] * w


@njit(cache=True)
def _source_share(t, n, inertialize):  # noqa: ANN001, ANN202 - compose._source_share
    if inertialize:
        return 1.0 if t == 0 else 0.0
    return _source_weight(t, n)


@njit(cache=True, inline="always")
def _source_weight(t, n):  # noqa: ANN001, ANN202 - blend.source_weights(n)[t]
    p = (t + 1.0) / (n + 1.0)
    return 1.0 - p * p * p * (p * (6.0 * p - 15.0) + 10.0)


@njit(cache=True)
def _clip_row(clip, frame, clip_start):  # noqa: ANN001, ANN202 - the table row of int(frame), clamped into the clip
    # every caller passes (int, float), as to _corrected: one compiled signature each
    return clip_start[clip] + min(max(int(frame), 0), clip_start[clip + 1] - clip_start[clip] - 1)


@njit(cache=True)
def _body_heading(body, clip_start, heading, src_clip, src_frame, dst_clip, dst_frame,  # noqa: ANN001, ANN202
                  theta, inertialize):  # noqa: ANN001
    """compose.body_heading; the transition columns are the whole-body layer's."""
    if body[EDGE] < 0.0:
        return heading[_clip_row(int(body[CLIP]), body[FRAME], clip_start)] + body[THETA]
    t = int(body[BT])
    at = t + int(body[BOFF])
    e = int(body[EDGE])
    src = heading[_clip_row(np.int64(src_clip[e]), float(src_frame[e] + at), clip_start)]
    dst = heading[_clip_row(np.int64(dst_clip[e]), float(dst_frame[e] + at), clip_start)] + theta[e]
    dst += np.rint((src - dst) / (2 * np.pi)) * 2 * np.pi
    w = _source_share(t, int(body[BLEN]), inertialize)
    return w * src + (1.0 - w) * dst + body[THETA]


@njit(cache=True)
def _corrected(li, clip, frame, heading_now, aw, clip_start, heading, q):  # noqa: ANN001, ANN202
    """splice.posture_rotation."""
    row = _clip_row(clip, frame, clip_start)
    turn = about_y(heading_now - heading[row])
    world = qmul(turn[0], turn[1], turn[2], turn[3], q[row, li, 0], q[row, li, 1], q[row, li, 2], q[row, li, 3])
    return qmul(-aw[0], -aw[1], -aw[2], aw[3], world[0], world[1], world[2], world[3])


@njit(cache=True)
def _splice(li, tr, rot, heading_now, clip_start, heading, root_world, src_clip, src_frame,  # noqa: ANN001, ANN202
            dst_clip, dst_frame, chain, chain_size):  # noqa: ANN001
    """compose.splice_posture: layer ``li``'s root rotation; the transition columns and the
    attachment chain are that layer's."""
    aw = (rot[chain[0], 0], rot[chain[0], 1], rot[chain[0], 2], rot[chain[0], 3])
    for i in range(1, chain_size):
        j = chain[i]
        aw = qmul(aw[0], aw[1], aw[2], aw[3], rot[j, 0], rot[j, 1], rot[j, 2], rot[j, 3])
    if tr[EDGE] < 0.0:
        return _corrected(li, int(tr[CLIP]), tr[FRAME], heading_now, aw, clip_start, heading, root_world)
    t = int(tr[BT])
    at = t + int(tr[BOFF])
    e = int(tr[EDGE])
    a = _corrected(li, np.int64(src_clip[e]), float(src_frame[e] + at), heading_now, aw, clip_start, heading,
                   root_world)
    b = _corrected(li, np.int64(dst_clip[e]), float(dst_frame[e] + at), heading_now, aw, clip_start, heading,
                   root_world)
    return slerp(a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3], 1.0 - _source_weight(t, int(tr[BLEN])))


@njit(cache=True)
def finish_pose(row, body, rot, trans, feet, flags, foot_state, contact, wq, wp,  # noqa: ANN001, ANN201
                clip_start, src_clip, src_frame, dst_clip, dst_frame):  # noqa: ANN001
    """The post-process of a row's final pose (J, 4), (J, 3), in place: foot locking on the
    whole-body motion's contacts (compose.foot_contacts: ``contact`` (2, legs) gets the shown
    side's, then the other side's); the transition columns are the whole-body layer's."""
    if not flags[F_FOOT_LOCK] or contact.shape[1] == 0:
        return
    if body[EDGE] < 0.0:
        at = _clip_row(int(body[CLIP]), body[FRAME], clip_start)
        other = at
    else:
        t = int(body[BT])
        shifted = t + int(body[BOFF])
        e = int(body[EDGE])
        src = _clip_row(np.int64(src_clip[e]), float(src_frame[e] + shifted), clip_start)
        dst = _clip_row(np.int64(dst_clip[e]), float(dst_frame[e] + shifted), clip_start)
        share = _source_share(t, int(body[BLEN]), flags[F_INERTIALIZE])
        at, other = (src, dst) if share >= 0.5 else (dst, src)
        if min(share, 1.0 - share) < HOLD_SHARE:
            other = at
    for leg in range(contact.shape[1]):
        contact[0, leg], contact[1, leg] = feet.contacts[at, leg], feet.contacts[other, leg]
    lock_step(rot, trans, feet.chains, feet.lengths, feet.slots, contact, body[EDGE] >= 0.0, foot_state[row],
              feet.knee_lo, feet.knee_hi, feet.release, wq, wp)


@njit(cache=True, inline="always")  # into step_rows, its one caller: compiled and optimized once, there
def _compose(row, r, g, feet, flags, scratch):  # noqa: ANN001, ANN202
    """compose.pose of one row into its pose buffers, then finish_pose."""
    tf, slot_rot, slot_trans, out_rot, out_trans = r.tracks, r.slot_rot, r.slot_trans, r.out_rot, r.out_trans
    foot_state, tmp_r, tmp_t = r.foot_state, scratch.rot, scratch.trans
    contact, wq, wp = scratch.contact, scratch.wq, scratch.wp
    clip_start, clip_rot, clip_trans = g.clip_start, g.clip_rot, g.clip_trans
    heading, root_world = g.heading, g.root_world
    src_clip, src_frame, dst_clip, dst_frame = g.src_clip, g.src_frame, g.dst_clip, g.dst_frame
    layer_joints, layer_size, root_joint, order = g.layer_joints, g.layer_size, g.root_joint, g.order
    attach_chain, attach_size, slot_offset, all_joints = g.attach_chain, g.attach_size, g.slot_offset, g.all_joints
    root, window = flags[F_ROOT], flags[F_WINDOW]
    rot, trans = out_rot[row], out_trans[row]
    body = tf[row, root]
    n_joints = rot.shape[0]
    if body[EDGE] >= 0.0:
        t = int(body[BT])
        _copy_slot(slot_rot[row, t], slot_trans[row, t], slot_offset[root], all_joints, n_joints, rot, trans)
    else:
        _sample(int(body[CLIP]), body[FRAME], all_joints, n_joints, clip_start, clip_rot, clip_trans, rot, trans)
        if body[THETA] != 0.0 or body[X0] != 0.0 or body[Z0] != 0.0:
            align_root_pose(rot, trans, g.moved, body[THETA], body[X0], body[Z0])
    heading_now = 0.0
    heading_known = False
    for k in range(order.size):
        li = order[k]
        tr = tf[row, li]
        if li == root or tr[MODE] == FOLLOW:
            continue
        joints, n = layer_joints[li], layer_size[li]
        if tr[EDGE] >= 0.0:
            t = int(tr[BT])
            _copy_slot(slot_rot[row, t], slot_trans[row, t], slot_offset[li], joints, n, tmp_r, tmp_t)
        else:
            _sample(int(tr[CLIP]), tr[FRAME], joints, n, clip_start, clip_rot, clip_trans, tmp_r, tmp_t)
        if flags[F_SPLICE_POSTURE]:
            if not heading_known:
                heading_now = _body_heading(body, clip_start, heading, src_clip[root], src_frame[root], dst_clip[root],
                                            dst_frame[root], g.theta[root], flags[F_INERTIALIZE])
                heading_known = True
            rj = root_joint[li]
            tmp_r[rj, 0], tmp_r[rj, 1], tmp_r[rj, 2], tmp_r[rj, 3] = _splice(
                li, tr, rot, heading_now, clip_start, heading, root_world, src_clip[li], src_frame[li], dst_clip[li],
                dst_frame[li], attach_chain[li], attach_size[li],
            )
        if tr[MODE] == FADE or tr[MODE] == FADE_IN:
            w = g.source_weights[min(int(tr[FADE_T]), window - 1)]
            if tr[MODE] == FADE_IN:  # the part's own share: blend.source_weights' rise over FADE_LEN frames
                p = (min(tr[FADE_T], tr[FADE_LEN] - 1.0) + 1.0) / (tr[FADE_LEN] + 1.0)
                w = p * p * p * (p * (6.0 * p - 15.0) + 10.0)
            for i in range(n):
                j = joints[i]
                rot[j, 0], rot[j, 1], rot[j, 2], rot[j, 3] = slerp(
                    rot[j, 0], rot[j, 1], rot[j, 2], rot[j, 3], tmp_r[j, 0], tmp_r[j, 1], tmp_r[j, 2], tmp_r[j, 3], w
                )
                for d in range(3):
                    trans[j, d] = trans[j, d] + (tmp_t[j, d] - trans[j, d]) * w
        else:
            for i in range(n):
                j = joints[i]
                _copy_joint(tmp_r, tmp_t, j, rot, trans)
    finish_pose(row, body, rot, trans, feet, flags, foot_state, contact, wq, wp, clip_start, src_clip[root],
                src_frame[root], dst_clip[root], dst_frame[root])
    follow_helpers(rot, trans, g.follow)


@njit(cache=True)
def step_rows(which, n, advance, rows, slow, tables, foot, flags, params, scratch):  # noqa: ANN001, ANN201
    """With ``advance``: step every row of ``which[:n]`` whose step is quiet (advance its tracks in
    ``rows``, count the step and the whole-body clip's frame in ``played``, compose); the others go
    to ``slow``, untouched. Returns how many. Without ``advance``: compose the poses of
    ``which[:n]`` (steps the Python code made) and return 0. One kernel for both: numba compiles
    and optimizes a kernel's callees (all of the composition) again into every kernel that calls
    them, about 2 s of a fresh install's first run per kernel.

    ``rows``, ``tables``, ``foot``, ``scratch``: the fields of Rows, KernelTables, FootTables and
    Scratch as plain tuples (``tuple(named)``), named here."""
    r, g, feet, scratch = Rows(*rows), KernelTables(*tables), FootTables(*foot), Scratch(*scratch)
    tf, steps, played, work = r.tracks, r.steps, r.played, scratch.work
    n_slow = 0
    for i in range(n):
        row = which[i]
        if advance:
            for li in range(work.shape[0]):
                for f in range(work.shape[1]):
                    work[li, f] = tf[row, li, f]
            if not _advance(work, g, flags, params):
                slow[n_slow] = row
                n_slow += 1
                continue
            for li in range(work.shape[0]):
                for f in range(work.shape[1]):
                    tf[row, li, f] = work[li, f]
            steps[row] += 1
            played[row, int(work[flags[F_ROOT], CLIP])] += 1
        _compose(row, r, g, feet, flags, scratch)
    return n_slow
