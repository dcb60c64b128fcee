"""Foot locking: a planted foot stays where it was planted through transitions, blends and layer
composition, held by two-bone IK on the leg, and lets go smoothly when its contact ends.

Per frame, for each leg: while the motion being played says the toe is in contact, the toe is
pinned where it touched down; the ankle's IK target is the ankle moved by the toe's slip, so the
foot keeps its own orientation. The IK turns the hip and the knee in the plane the leg already
bends in (the knee keeps its direction), with the knee angle clamped to the range the clips
themselves show, so it never hyperextends or folds further than captured; the ankle keeps its
world rotation. When the contact ends, the remaining pull and its velocity decay on a critically
damped spring (half-life ``release_seconds`` or longer, as the slip it gathered needs).

The per-frame work is two numba calls over preallocated arrays (no allocation per frame).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mlmg.motion.feet import LIFT_SPEED, Leg, find_legs, knee_angles, leg_length
from mlmg.motion.quat_jit import qmul as _qmul
from mlmg.motion.quat_jit import qrot as _qrot
from mlmg.motion.resample import MAX_FPS, MIN_FPS
from mlmg.motion.skeleton import Skeleton

# per leg: anchor (3), pull at release (3), pull now (3), locked, frames since release, frames the
# release lasts (0: none), the pull's velocity at release (3, per frame), the spring's decay per frame,
# the leg could not reach its pin last frame, the pin was let go for that until the contact ends
STATE_FIELDS = 18
# A pin the leg cannot reach within the clips' knee range (by more than REACH_SLACK of its length)
# for REACH_PATIENCE seconds is let go. The IK then points the straightest leg at the pin, which
# lifts the foot: a step's toe-off does so for a few frames, but after a transition into a stance
# elsewhere the pin stayed out of reach as long as the stance lasted, and held the foot off the
# floor (the ankle 13 cm for 6 s on the sample's run-to-bow). Pulling only as far as the leg reaches, at the
# motion's height, was tried too: it drags the toe, and doubled the slide of a walk's planted feet.
REACH_SLACK = 0.05
REACH_PATIENCE = 0.25
# A released pull decays so that it adds at most this acceleration to the foot (leg lengths per s^2,
# about 4 m/s^2 for an 85 cm leg; a stepping foot reaches 25 m/s^2): a slip of 10 cm decays with a
# half-life of 0.2 s instead of the shortest, ``release_seconds``.
RELEASE_ACCEL = 5.0
# In a blend, a pin the shown side's contact started stays while the other side still has the toe
# planted and weighs at least this share of the frame: the two clips seldom touch down on the same
# frame, and a pin dropped when the shown side changes is released and re-planted a frame later.
HOLD_SHARE = 0.25


@njit(cache=True)
def _chain_world(rot, trans, chain, n, wq, wp):  # noqa: ANN001, ANN202
    """World quaternions and positions of chain[0..n) (root first) into wq (n, 4), wp (n, 3)."""
    q = (rot[chain[0], 0], rot[chain[0], 1], rot[chain[0], 2], rot[chain[0], 3])
    p = (trans[chain[0], 0], trans[chain[0], 1], trans[chain[0], 2])
    for i in range(n):
        j = chain[i]
        if i > 0:
            o = _qrot(q[0], q[1], q[2], q[3], trans[j, 0], trans[j, 1], trans[j, 2])
            p = (p[0] + o[0], p[1] + o[1], p[2] + o[2])
            q = _qmul(q[0], q[1], q[2], q[3], rot[j, 0], rot[j, 1], rot[j, 2], rot[j, 3])
        wq[i, 0], wq[i, 1], wq[i, 2], wq[i, 3] = q
        wp[i, 0], wp[i, 1], wp[i, 2] = p


@njit(cache=True)
def _axis_angle_quat(ax, ay, az, angle):  # noqa: ANN001, ANN202
    norm = math.sqrt(ax * ax + ay * ay + az * az)
    if norm < 1e-12 or abs(angle) < 1e-12:
        return 0.0, 0.0, 0.0, 1.0
    s = math.sin(0.5 * angle) / norm
    return ax * s, ay * s, az * s, math.cos(0.5 * angle)


@njit(cache=True)
def _angle(ux, uy, uz, vx, vy, vz):  # noqa: ANN001, ANN202
    nu = math.sqrt(ux * ux + uy * uy + uz * uz)
    nv = math.sqrt(vx * vx + vy * vy + vz * vz)
    if nu < 1e-12 or nv < 1e-12:
        return 0.0
    c = (ux * vx + uy * vy + uz * vz) / (nu * nv)
    return math.acos(min(1.0, max(-1.0, c)))


@njit(cache=True)
def _solve_legs(rot, trans, chains, lengths, slots, state, knee_lo, knee_hi, wq, wp):  # noqa: ANN001, ANN202, C901
    """Move each pulled leg's ankle by its pull (``state[leg, 6:9]``) with two-bone IK (in place on
    ``rot``); ``state[leg, 16]`` counts the frames in a row it was out of reach (``REACH_PATIENCE``).

    ``slots[leg]`` = positions of hip, knee, ankle within the leg's chain; ``knee_lo/hi`` the
    interior knee angles (radians) that the clips show, which bound the hip-ankle reach."""
    for leg in range(chains.shape[0]):
        dx, dy, dz = state[leg, 6], state[leg, 7], state[leg, 8]
        out_for = state[leg, 16]
        state[leg, 16] = 0.0
        if dx * dx + dy * dy + dz * dz < 1e-12:
            continue
        chain = chains[leg]
        _chain_world(rot, trans, chain, lengths[leg], wq, wp)
        h, k, a = slots[leg, 0], slots[leg, 1], slots[leg, 2]
        ax, ay, az = wp[h, 0], wp[h, 1], wp[h, 2]
        bx, by, bz = wp[k, 0], wp[k, 1], wp[k, 2]
        cx, cy, cz = wp[a, 0], wp[a, 1], wp[a, 2]
        tx, ty, tz = cx + dx, cy + dy, cz + dz
        lab = math.sqrt((bx - ax) ** 2 + (by - ay) ** 2 + (bz - az) ** 2)
        lcb = math.sqrt((bx - cx) ** 2 + (by - cy) ** 2 + (bz - cz) ** 2)
        lat = math.sqrt((tx - ax) ** 2 + (ty - ay) ** 2 + (tz - az) ** 2)
        if lab < 1e-9 or lcb < 1e-9:
            continue
        reach_lo = math.sqrt(max(lab * lab + lcb * lcb - 2.0 * lab * lcb * math.cos(knee_lo[leg]), 0.0))
        reach_hi = math.sqrt(max(lab * lab + lcb * lcb - 2.0 * lab * lcb * math.cos(knee_hi[leg]), 0.0))
        slack = REACH_SLACK * (lab + lcb)
        if lat > reach_hi + slack or lat < reach_lo - slack:
            state[leg, 16] = out_for + 1.0
        lat = min(max(lat, reach_lo), reach_hi)
        if lat < 1e-9:
            continue
        ac_ab_0 = _angle(cx - ax, cy - ay, cz - az, bx - ax, by - ay, bz - az)
        ba_bc_0 = _angle(ax - bx, ay - by, az - bz, cx - bx, cy - by, cz - bz)
        ac_at_0 = _angle(cx - ax, cy - ay, cz - az, tx - ax, ty - ay, tz - az)
        ac_ab_1 = math.acos(min(1.0, max(-1.0, (lcb * lcb - lab * lab - lat * lat) / (-2.0 * lab * lat))))
        ba_bc_1 = math.acos(min(1.0, max(-1.0, (lat * lat - lab * lab - lcb * lcb) / (-2.0 * lab * lcb))))
        # the bend plane's normal (the knee keeps its direction), and the swing towards the target
        n0x = (cy - ay) * (bz - az) - (cz - az) * (by - ay)
        n0y = (cz - az) * (bx - ax) - (cx - ax) * (bz - az)
        n0z = (cx - ax) * (by - ay) - (cy - ay) * (bx - ax)
        n1x = (cy - ay) * (tz - az) - (cz - az) * (ty - ay)
        n1y = (cz - az) * (tx - ax) - (cx - ax) * (tz - az)
        n1z = (cx - ax) * (ty - ay) - (cy - ay) * (tx - ax)
        r0 = _axis_angle_quat(n0x, n0y, n0z, ac_ab_1 - ac_ab_0)
        r1 = _axis_angle_quat(n0x, n0y, n0z, ba_bc_1 - ba_bc_0)
        r2 = _axis_angle_quat(n1x, n1y, n1z, ac_at_0)
        turn = _qmul(r2[0], r2[1], r2[2], r2[3], r0[0], r0[1], r0[2], r0[3])
        hip_w = _qmul(turn[0], turn[1], turn[2], turn[3], wq[h, 0], wq[h, 1], wq[h, 2], wq[h, 3])
        knee_bent = _qmul(r1[0], r1[1], r1[2], r1[3], wq[k, 0], wq[k, 1], wq[k, 2], wq[k, 3])
        knee_w = _qmul(turn[0], turn[1], turn[2], turn[3], knee_bent[0], knee_bent[1], knee_bent[2], knee_bent[3])
        ankle_w = (wq[a, 0], wq[a, 1], wq[a, 2], wq[a, 3])
        parent_w = (wq[h - 1, 0], wq[h - 1, 1], wq[h - 1, 2], wq[h - 1, 3]) if h > 0 else (0.0, 0.0, 0.0, 1.0)
        # world -> local: local = conj(parent_world) * world; slots are consecutive in the chain
        for joint, world, parent in (
            (chain[h], hip_w, parent_w),
            (chain[k], knee_w, hip_w),
            (chain[a], ankle_w, knee_w),
        ):
            loc = _qmul(-parent[0], -parent[1], -parent[2], parent[3], world[0], world[1], world[2], world[3])
            rot[joint, 0], rot[joint, 1], rot[joint, 2], rot[joint, 3] = loc


@njit(cache=True)
def lock_step(rot, trans, chains, lengths, slots, contact, blending, state, knee_lo, knee_hi, release, wq, wp):  # noqa: ANN001, ANN202, E501, C901
    """One frame of locking for every leg (``state[leg]``: see ``STATE_FIELDS``).

    ``contact[0]`` is the contact of the motion shown, ``contact[1]`` that of the other side of a
    blend (the same outside one). A toe is pinned at a touch-down during a blend of the whole body
    (``blending``) or during a release, or when a blend starts while it is planted, and held until
    it lifts: outside blends the clip's feet are the capture's own, and a pin would only gather the
    capture's small slide and release it at once when the foot lifts. A pin also holds while only
    the other side has the toe planted (see ``HOLD_SHARE``) and the motion moves the toe no faster
    than a planted toe may move (``release[2]``, units per frame).

    Only the toe's ground position (x, z) is held; its height stays the motion's (unless the leg
    cannot reach), so a release never drags a lifting foot along the floor. A pin out of reach for
    ``release[3]`` frames is released as at a lift-off, and the toe is not pinned again before its
    contact ends (``REACH_PATIENCE``). A release hands the pull and its velocity to a critically
    damped spring (the toe starts from rest, as it was pinned), whose half-life is at least
    ``release[0]`` frames and long enough that the pull adds at most ``release[1]`` units per
    frame^2; its last 60 % also taper it to exactly zero."""
    for leg in range(chains.shape[0]):
        n = lengths[leg]
        _chain_world(rot, trans, chains[leg], n, wq, wp)
        toe = (wp[n - 1, 0], wp[n - 1, 1], wp[n - 1, 2])
        st = state[leg]
        locked, fading = st[9] != 0.0, st[11] > 0.0
        if not contact[0, leg]:
            st[17] = 0.0  # a pin given up for its reach may start again at the next touch-down
        out_of_reach = locked and st[16] >= release[3]
        held = False
        if locked and contact[1, leg] and not contact[0, leg]:
            dx, dz = st[0] - toe[0] - st[6], st[2] - toe[2] - st[8]  # how far the motion moved the toe
            held = dx * dx + dz * dz <= release[2] * release[2]
        pinned = (contact[0, leg] and (locked or blending or fading)) or held
        if pinned and not out_of_reach and st[17] == 0.0:
            if not locked:  # pin the toe where it is shown (with what a release still pulls)
                st[9], st[11] = 1.0, 0.0
                for d in range(3):
                    st[d] = toe[d] + st[6 + d]
            for d in (0, 2):
                st[6 + d] = st[d] - toe[d]
        elif locked:  # lift-off, or out of reach: the pull and its velocity go to the spring
            if out_of_reach:
                st[17] = 1.0
            for d in (0, 2):
                now = st[d] - toe[d]
                st[12 + d] = now - st[6 + d]
                st[3 + d] = now
                st[6 + d] = now
            slip = math.sqrt(st[3] * st[3] + st[5] * st[5])
            halflife = max(release[0], 2.0 * math.log(2.0) * math.sqrt(slip / release[1]))
            st[9], st[10], st[11], st[15] = 0.0, 0.0, math.ceil(4.0 * halflife), 2.0 * math.log(2.0) / halflife
        elif fading:
            st[10] += 1.0
            t, length, y = st[10], st[11], st[15]
            if t >= length:
                st[11] = 0.0
                st[6], st[7], st[8] = 0.0, 0.0, 0.0
            else:
                u = min(1.0, (length - t) / (0.6 * length))
                fade = math.exp(-y * t) * u * u * (3.0 - 2.0 * u)
                for d in (0, 2):
                    st[6 + d] = (st[3 + d] + (st[12 + d] + y * st[3 + d]) * t) * fade
        else:
            st[6], st[7], st[8] = 0.0, 0.0, 0.0
    _solve_legs(rot, trans, chains, lengths, slots, state, knee_lo, knee_hi, wq, wp)


class FootLock:
    """Keeps planted feet in place on a stream of composed poses (one instance per character)."""

    def __init__(
        self, skeleton: Skeleton, knee_range: np.ndarray, fps: float, release_seconds: float = 0.1,
        release_accel: float = RELEASE_ACCEL,
    ):
        if not MIN_FPS <= fps <= MAX_FPS:  # graph files and BVH are held to this; 1e300 overflowed below
            raise ValueError(f"a foot lock at {fps!r} fps: the rate must be {MIN_FPS:g} to {MAX_FPS:g}")
        self.legs: list[Leg] = find_legs(skeleton)
        n = len(self.legs)
        depth = max((len(skeleton.ancestors(leg.toe)) for leg in self.legs), default=1)
        self.chains = np.zeros((n, depth), dtype=np.int64)
        self.lengths = np.zeros(n, dtype=np.int64)
        self.slots = np.zeros((n, 3), dtype=np.int64)
        self.knee_lo = np.ascontiguousarray(knee_range[:, 0], dtype=np.float64)
        self.knee_hi = np.ascontiguousarray(knee_range[:, 1], dtype=np.float64)
        for i, leg in enumerate(self.legs):
            chain = skeleton.ancestors(leg.toe)
            self.chains[i, : len(chain)] = chain
            self.lengths[i] = len(chain)
            self.slots[i] = [chain.index(leg.hip), chain.index(leg.knee), chain.index(leg.ankle)]
        leg = float(np.mean([leg_length(skeleton, g) for g in self.legs])) if self.legs else 1.0
        # the shortest half-life of a release in frames; its acceleration bound in units per frame^2;
        # the fastest a planted toe moves (the contact rule's), in units per frame; the frames a pin
        # may stay out of reach
        self.release = np.array([max(1.0, release_seconds * fps), release_accel * leg / fps**2, LIFT_SPEED * leg / fps,
                                 max(1.0, REACH_PATIENCE * fps)])  # fmt: skip
        self.state = np.zeros((n, STATE_FIELDS))
        self._contact = np.zeros((2, n), dtype=np.bool_)  # the shown side's contacts, the other side's
        self._wq = np.zeros((depth, 4))
        self._wp = np.zeros((depth, 3))

    def apply(
        self, rotations: np.ndarray, translations: np.ndarray, contact: np.ndarray, blending: bool,
        other: np.ndarray | None = None,
    ) -> None:
        """Pin the toes of the legs in ``contact`` (a bool per leg) on this pose, in place;
        ``blending``: the whole body is inside a blend, ``other``: the contacts of its other side
        (which keep a pin held, never start one)."""
        if self.legs:
            self._contact[0] = contact
            self._contact[1] = contact if other is None else other
            lock_step(
                rotations, translations, self.chains, self.lengths, self.slots, self._contact, blending, self.state,
                self.knee_lo, self.knee_hi, self.release, self._wq, self._wp,
            )

    @property
    def locked(self) -> np.ndarray:
        """Which legs are pinned now."""
        return self.state[:, 9] != 0.0


def knee_range(skeleton: Skeleton, positions: list[np.ndarray]) -> np.ndarray:
    """(legs, 2) smallest and largest knee angle over the clips' frames: the IK's limits."""
    legs = find_legs(skeleton)
    if not legs or not positions:
        return np.zeros((len(legs), 2))
    angles = np.concatenate([knee_angles(p, legs) for p in positions])
    return np.stack([angles.min(axis=0), angles.max(axis=0)], axis=1)
