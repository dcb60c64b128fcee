"""The build's plausibility phase: for every (parent clip, part clip) pair a child layer can play,
how wrong the composed body looks (docs/architecture.md, "Plausibility").

A pair is composed as the run time composes it with its default splice (``runtime/splice.py``):
the part's joints from the part clip, turned about the vertical by the two clips' smoothed
headings and hung from the parent clip's joint the part's root sits on; every other joint from
the parent clip. ``SAMPLES`` frames of each clip (spread evenly over its OMS segments) are
composed with each other, all pairs of them, and three depths are taken, the worst over them:

- ``penetration``: capsules along the bones; the deepest overlap of one of the part's bones with
  one of the rest of the body's (bones that share a joint, or touch through one, are left out);
- ``hand``: how far a hand (an end joint off the torso, not the head) is inside the torso's or
  the head's capsule;
- ``floor``: how far a joint of the part is below the floor (the planted toes' median height).

Each is stored as how much deeper the pair goes than the part clip goes over its own body, as
captured (each sample composed with the same frame of its own clip): what a clip shows is
plausible, and a capsule figure's errors (hands clasped on a belly its capsule makes too deep)
cancel. A pair is flagged when a depth is over its bound (``BOUNDS``, in shares of the figure's
height ``h``: 0.035 h for a bone or a hand, 0.02 h for the floor). ``h`` is
``construct.threshold.figure_height`` (toes to the head joint: 135 cm for Bandai's figure).

Radii, in shares of h: the torso's bones (from the pelvis up to the neck) 0.06 h, the neck
0.035 h, the head a capsule 0.06 h long above the head joint, 0.055 h round; a limb's bone 0.14
of its length, at most 0.035 h (bones thinner than 0.015 h, a clavicle or a toe, take no part in
the penetration test). Everything is numpy over chunks of pairs x samples x samples x segment
pairs, the segment pairs that cannot meet left out first by bounding spheres.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mlmg.graph.multilayer import MultiLayerGraph
from mlmg.graph.plausibility import MEASURES, Plausibility
from mlmg.motion.alignment import smoothed_heading
from mlmg.motion.skeleton import Skeleton, world_transforms

SAMPLES = 8  # frames per clip composed with each of the parent clip's
PARTS_PER_PARENT = 64  # the part clips measured under each parent clip: those of the lowest OMS
# x the figure's height: how deep a pair may go on each measure before it is flagged
BOUNDS = {"penetration": 0.035, "hand": 0.035, "floor": 0.02}
TORSO_RADIUS, NECK_RADIUS, HEAD_RADIUS, HEAD_LENGTH = 0.06, 0.035, 0.055, 0.06  # x the height
LIMB_RADIUS, LIMB_RADIUS_MAX = 0.14, 0.035  # x the bone's length, at most x the height
THIN = 0.015  # x the height: bones of a smaller radius take no part in the penetration test
CHUNK_POSES = 1 << 12  # composed poses measured at once (memory: about 40 KB each)


@dataclass(frozen=True)
class Capsules:
    """The figure as capsules: bones as rows of a pose array (the skeleton's joints, then one
    virtual joint, the head's top), their radii, the torso's and head's bones, and the hands."""

    bones: np.ndarray  # (B, 2) rows: a bone's two ends
    radii: np.ndarray  # (B,)
    trunk: np.ndarray  # indices of the bones of the torso, the neck and the head
    hands: np.ndarray  # rows of the hands
    head: int  # the head joint; its top is row n_joints
    neck: int
    parents: np.ndarray  # (J + 1,) each row's parent row (-1 for the root)
    height: float

    @classmethod
    def of(cls, skeleton: Skeleton, positions: np.ndarray, height: float) -> Capsules:
        """The capsules of ``skeleton``, the head found as the highest end joint on average over
        ``positions`` (F, J, 3) of some frames."""
        weights = skeleton.figure_weights
        pelvis = skeleton.pelvis()
        kept = [j for j in skeleton.figure if weights[j] == 1.0]  # no helper, no finger or toe cluster
        kept_set = set(kept)
        ends = [j for j in kept if not any(c in kept_set for c in skeleton.children(j))]
        mean_y = positions[:, :, 1].mean(axis=0)
        head = max(ends, key=lambda j: mean_y[j])
        torso = skeleton.ancestors(head)  # root ... pelvis ... head
        torso = torso[torso.index(pelvis):]
        neck = int(skeleton.parents[head])
        hands = [j for j in ends if j != head and _joins_torso_above(skeleton, j, torso, pelvis)]
        length = np.linalg.norm(positions[:, :, :] - positions[:, skeleton.parents.clip(0)], axis=2).mean(axis=0)
        bones, radii, trunk = [], [], []
        for j in sorted(kept_set - {pelvis}):
            p = int(skeleton.parents[j])
            if p not in kept_set or length[j] < 1e-3 * height:
                continue
            if j in torso:
                trunk.append(len(bones))
                radii.append((NECK_RADIUS if j == head else TORSO_RADIUS) * height)
            else:
                radii.append(min(LIMB_RADIUS * length[j], LIMB_RADIUS_MAX * height))
            bones.append((p, j))
        trunk.append(len(bones))
        bones.append((head, skeleton.n_joints))
        radii.append(HEAD_RADIUS * height)
        return cls(np.array(bones, dtype=np.int64), np.array(radii), np.array(trunk, dtype=np.int64),
                   np.array(hands, dtype=np.int64), head, neck, np.append(skeleton.parents, head), height)

    def with_head_top(self, positions: np.ndarray, height: float) -> np.ndarray:
        """(..., J, 3) positions with the head's top appended as row J: ``HEAD_LENGTH`` x the
        height above the head joint, along the neck."""
        up = positions[..., self.head, :] - positions[..., self.neck, :]
        up /= np.maximum(np.linalg.norm(up, axis=-1, keepdims=True), 1e-9)
        top = positions[..., self.head, :] + HEAD_LENGTH * height * up
        return np.concatenate([positions, top[..., None, :]], axis=-2)


def _joins_torso_above(skeleton: Skeleton, joint: int, torso: list[int], pelvis: int) -> bool:
    """Whether ``joint``'s chain leaves the torso above the pelvis (an arm, not a leg)."""
    for a in reversed(skeleton.ancestors(joint)):
        if a in torso:
            return a != pelvis
    return False


def floor_height(graph: MultiLayerGraph, positions: Sequence[np.ndarray]) -> float:
    """The floor: the median height of the planted toes over every clip (of the lowest joint of
    each frame where the figure has no legs)."""
    feet = graph.feet
    if feet is not None and feet.legs and feet.contacts.any():
        toes = [leg.toe for leg in feet.legs]
        heights = np.concatenate([
            pos[:, toes, 1][feet.contacts[feet.starts[c] : feet.starts[c + 1]]] for c, pos in enumerate(positions)
        ])
        return float(np.median(heights))
    figure = sorted(graph.skeleton.figure)
    return float(np.median(np.concatenate([pos[:, figure, 1].min(axis=1) for pos in positions])))


def sample_frames(n_frames: int, segment: int, samples: int = SAMPLES) -> np.ndarray:
    """``samples`` frames spread evenly over a clip's OMS segments: their middles, or as many
    evenly spaced frames when the clip has fewer segments than samples."""
    middles = np.arange(segment // 2, n_frames, segment)
    if middles.size >= samples:
        return middles[np.linspace(0, middles.size - 1, samples).round().astype(np.int64)]
    return np.linspace(0, n_frames - 1, samples).round().astype(np.int64)


def measure_plausibility(graph: MultiLayerGraph, positions: Sequence[np.ndarray], height: float,
                         samples: int = SAMPLES, parts_per_parent: int = PARTS_PER_PARENT) -> None:
    """The build's plausibility phase: every child layer's ``plausibility``, over the pairs it can
    play (rule 1: the parent's clip in the layer's graph and its own; the part's clip in the
    layer's graph) that OMS lets through: under each parent clip the ``parts_per_parent`` part
    clips that fit it best (all of them on the sample), so the work grows with the clips, not
    their square. ``positions`` are the clips' world joint positions, ``height`` the figure's."""
    capsules = Capsules.of(graph.skeleton, positions[0], height)
    floor = floor_height(graph, positions)
    clips = ClipSamples.of(graph, positions, capsules, height, samples)
    bounds = np.array([BOUNDS[m] for m in MEASURES]) * height
    for li, lg in enumerate(graph.layers):
        if lg.parent < 0:
            continue
        present = lg.graph.clips_present()
        parents = np.intersect1d(present, graph.layers[lg.parent].graph.clips_present())
        best = np.argsort(lg.oms[np.ix_(parents, present)], axis=1, kind="stable")[:, :parts_per_parent]
        p, c = np.repeat(parents, best.shape[1]), present[best].ravel()
        measurer = LayerMeasure(LayerPoses(graph, li, clips, capsules), capsules, floor)
        depths, _ = measurer.depths(p, c)
        own = np.zeros((len(graph.clips), len(MEASURES)))
        own[present] = measurer.captured(present)
        lg.plausibility = Plausibility(np.stack([p, c]), np.maximum(depths - own[c], 0.0), bounds, samples,
                                       len(graph.clips))


@dataclass(frozen=True)
class ClipSamples:
    """Every clip's sampled frames: their world positions with the head's top (F, J + 1, 3) and
    the smoothed heading the splice turns by."""

    frames: list[np.ndarray]
    positions: list[np.ndarray]
    headings: list[np.ndarray]

    @classmethod
    def of(cls, graph: MultiLayerGraph, positions: Sequence[np.ndarray], capsules: Capsules, height: float,
           samples: int = SAMPLES) -> ClipSamples:
        sk = graph.skeleton
        frames = [sample_frames(c.n_frames, graph.oms_segment, samples) for c in graph.clips]
        chain = list(sk.pelvis_chain)
        headings = []
        for c, clip in zip(frames, graph.clips, strict=True):
            rot, _ = world_transforms(sk, clip.rotations, clip.translations, chain)
            yaw = np.arctan2(rot[:, -1, 0, 2], rot[:, -1, 2, 2])  # quat.yaw of the pelvis' world rotation
            headings.append(smoothed_heading(yaw, clip.fps)[c])
        return cls(frames, [capsules.with_head_top(p[f], height) for p, f in zip(positions, frames, strict=True)],
                   headings)


class LayerPoses:
    """One child layer's sampled poses, ready to compose: per clip and sample, the body in its own
    heading's frame about the part root's ground point, the part root's height, and the part about
    its root in the part clip's heading's frame."""

    def __init__(self, graph: MultiLayerGraph, li: int, clips: ClipSamples, capsules: Capsules):
        sk = graph.skeleton
        joints = graph.layers[li].layer.joints
        root = next(int(j) for j in joints if int(sk.parents[j]) not in joints)
        rows = np.zeros(sk.n_joints + 1, dtype=bool)
        rows[list(joints)] = True
        rows[sk.n_joints] = rows[capsules.head]
        self.part_rows = rows  # which rows of a composed pose the part clip gives
        rest, attach_y, part = [], [], []
        for pos, heading in zip(clips.positions, clips.headings, strict=True):
            at = pos[:, root]
            rest.append(_turn(pos - (at * np.array([1.0, 0.0, 1.0]))[:, None], -heading))
            attach_y.append(at[:, 1])
            part.append(_turn(pos - at[:, None], -heading))
        self.rest, self.attach_y, self.part = np.stack(rest), np.stack(attach_y), np.stack(part)
        self.rest_xyz = np.moveaxis(self.rest, -1, 0).astype(np.float32)  # (3, N, S, rows)
        self.part_xyz = np.moveaxis(self.part, -1, 0).astype(np.float32)

    def compose(self, parents: np.ndarray, parts: np.ndarray) -> np.ndarray:
        """Composed poses (M, S, S, rows, 3) of pairs ``parents[i]`` x ``parts[i]``: sample f of
        the parent clip with sample g of the part clip at [i, f, g]."""
        rest = self.rest[parents][:, :, None]  # (M, S, 1, R, 3)
        lift = np.zeros((parents.size, self.attach_y.shape[1], 1, 1, 3))
        lift[..., 1] = self.attach_y[parents][:, :, None, None]
        part = self.part[parts][:, None] + lift  # (M, S, S, R, 3)
        return np.where(self.part_rows[:, None], part, rest)


def _turn(points: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """(F, J, 3) points turned about +Y by ``theta[f]`` (the alignment's convention)."""
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    out = points.copy()
    out[..., 0] = c * points[..., 0] + s * points[..., 2]
    out[..., 2] = -s * points[..., 0] + c * points[..., 2]
    return out


Vec = tuple[np.ndarray, np.ndarray, np.ndarray]  # x, y, z: arrays that broadcast together


def _sub(u: Vec, v: Vec) -> Vec:
    return u[0] - v[0], u[1] - v[1], u[2] - v[2]


def _dot(u: Vec, v: Vec) -> np.ndarray:
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def segment_distance(p1: Vec, q1: Vec, p2: Vec, q2: Vec) -> np.ndarray:
    """The distance between segments p1-q1 and p2-q2, elementwise, each point given by its
    coordinates (which broadcast: a term that depends on one side only is computed at that side's
    size): the closest points' parameters clamped onto both segments (after Ericson, Real-Time
    Collision Detection, 5.1.9). A segment may be a point."""
    d1, d2, r = _sub(q1, p1), _sub(q2, p2), _sub(p1, p2)
    a, e = np.maximum(_dot(d1, d1), 1e-12), np.maximum(_dot(d2, d2), 1e-12)
    b, c, f = _dot(d1, d2), _dot(d1, r), _dot(d2, r)
    denom = a * e - b * b
    s = np.clip((b * f - c * e) / np.maximum(denom, 1e-9 * a * e), 0.0, 1.0)  # parallel: any s, then t
    t = (b * s + f) / e
    s = np.where(t < 0.0, np.clip(-c / a, 0.0, 1.0), np.where(t > 1.0, np.clip((b - c) / a, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    gap = (r[0] + d1[0] * s - d2[0] * t, r[1] + d1[1] * s - d2[1] * t, r[2] + d1[2] * s - d2[2] * t)
    return np.sqrt(_dot(gap, gap))


class LayerMeasure:
    """The three depths of a child layer's pairs, from its :class:`LayerPoses`.

    Every test is a segment of the part (a bone, or a hand as a point) against a segment of the
    rest of the body: the part's from the part clip's samples, lifted to the parent's attachment
    height, the rest's from the parent clip's (a bone from the rest to the part's root is the
    parent's: the root sits where the parent puts it). A hand against the part's own torso (the
    upper body's) depends on the part clip alone; the floor on the two clips' lowest samples."""

    def __init__(self, poses: LayerPoses, capsules: Capsules, floor: float):
        self.poses, self.floor = poses, floor
        part, bones, radii = poses.part_rows, capsules.bones, capsules.radii
        own = part[bones].all(axis=1)  # a bone of the part: both ends from the part clip
        seen = radii >= THIN * capsules.height  # thinner bones (a clavicle, a toe) are left to the others
        seen &= ~_detached(part, capsules.parents)[bones].any(axis=1)
        mine, theirs = np.flatnonzero(own & seen), np.flatnonzero(~own & seen)
        a, b = np.repeat(mine, theirs.size), np.tile(theirs, mine.size)
        a, b = a[~_near(bones[a], bones[b], capsules)], b[~_near(bones[a], bones[b], capsules)]
        hands = capsules.hands[part[capsules.hands]]
        trunk_rest = capsules.trunk[~own[capsules.trunk]]
        h, t = np.repeat(hands, trunk_rest.size), np.tile(trunk_rest, hands.size)
        # segment pairs: the part's ends (rows), the rest's ends (rows), reach, measure (0 or 1)
        self.part_ends = np.concatenate([bones[a], np.stack([h, h], axis=1)]).reshape(-1, 2)
        self.rest_ends = np.concatenate([bones[b], bones[t]]).reshape(-1, 2)
        self.reach = np.concatenate([radii[a] + radii[b], radii[t]]).astype(np.float32)
        self.is_hand = np.concatenate([np.zeros(a.size, bool), np.ones(h.size, bool)])
        self.own_hand = self._own_hands(hands, capsules.trunk[own[capsules.trunk]], capsules)  # (N, S)
        self.lowest = (poses.part[..., 1][..., part]).min(axis=-1)  # (N, S): the part's lowest joint
        self.part_centre, self.part_radius = _bounding_spheres(poses.part, self.part_ends)
        self.rest_centre, self.rest_radius = _bounding_spheres(poses.rest, self.rest_ends)
        self.lift_mean = poses.attach_y.mean(axis=1)
        self.lift_spread = np.abs(poses.attach_y - self.lift_mean[:, None]).max(axis=1)

    def _own_hands(self, hands: np.ndarray, trunk: np.ndarray, capsules: Capsules) -> np.ndarray:
        """Per clip and sample, how deep a hand is in the part's own torso and head (N, S)."""
        part = np.moveaxis(self.poses.part, -1, 0)
        if hands.size == 0 or trunk.size == 0:
            return np.full(part.shape[1:3], -np.inf)
        h, t = np.repeat(hands, trunk.size), np.tile(trunk, hands.size)
        x = tuple(part[i][..., h] for i in range(3))
        d = segment_distance(x, x, tuple(part[i][..., capsules.bones[t, 0]] for i in range(3)),
                             tuple(part[i][..., capsules.bones[t, 1]] for i in range(3)))
        return (capsules.radii[t] - d).max(axis=-1)

    def depths(self, parents: np.ndarray, parts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per pair the three depths (M, 3), and where each is deepest (M, 3): the flat index
        ``f * S + g`` of the parent clip's and the part clip's samples.

        A pair's segment pair is measured only where the spheres that bound the two segments
        over all their samples (the part's lifted by the parent's mean attachment height, grown
        by its spread) come within their reach: about a quarter of the upper body's and half of
        an arm's on the sample."""
        n_s = self.poses.attach_y.shape[1]
        depth = np.zeros((parents.size, len(MEASURES)))
        where = np.zeros((parents.size, len(MEASURES)), np.int64)
        own = self.own_hand[parts]  # (M, S): the part clip's hands in its own torso, any parent frame
        depth[:, 1], where[:, 1] = own.max(axis=1), own.argmax(axis=1)
        low_f, low_g = self.poses.attach_y[parents].argmin(axis=1), self.lowest[parts].argmin(axis=1)
        depth[:, 2] = self.floor - self.poses.attach_y[parents, low_f] - self.lowest[parts, low_g]
        where[:, 2] = low_f * n_s + low_g
        step = max(1, CHUNK_POSES * 8 // self.reach.size) if self.reach.size else parents.size
        for lo in range(0, parents.size, step):
            p, c = parents[lo : lo + step], parts[lo : lo + step]
            pair, k = np.nonzero(self._may_meet(p, c))
            for s0 in range(0, pair.size, CHUNK_POSES):
                i, kk = pair[s0 : s0 + CHUNK_POSES], k[s0 : s0 + CHUNK_POSES]
                d = self._segment_depths(p[i], c[i], kk).reshape(i.size, n_s * n_s)
                worst, at = d.max(axis=1), d.argmax(axis=1)
                measure = self.is_hand[kk].astype(np.int64)
                order = np.lexsort((worst, measure, i))  # the last of each (pair, measure) is its worst
                last = np.ones(order.size, dtype=bool)
                last[:-1] = (i[order][1:] != i[order][:-1]) | (measure[order][1:] != measure[order][:-1])
                rows, cols, vals = lo + i[order][last], measure[order][last], worst[order][last]
                better = vals > depth[rows, cols]
                depth[rows[better], cols[better]] = vals[better]
                where[rows[better], cols[better]] = at[order][last][better]
        return np.maximum(depth, 0.0), where

    def captured(self, clips: np.ndarray) -> np.ndarray:
        """Per clip its three depths over its own body as captured (each sample with the same
        frame of the body: the composition of a clip with itself), (N, 3), >= 0."""
        n_s = self.poses.attach_y.shape[1]
        out = np.zeros((clips.size, len(MEASURES)))
        out[:, 1] = self.own_hand[clips].max(axis=1)
        out[:, 2] = self.floor - (self.poses.attach_y[clips] + self.lowest[clips]).min(axis=1)
        if self.reach.size:
            i, k = (a.ravel() for a in np.meshgrid(np.arange(clips.size), np.arange(self.reach.size), indexing="ij"))
            same = self._segment_depths(clips[i], clips[i], k)[:, np.arange(n_s), np.arange(n_s)].max(axis=1)
            same = same.reshape(clips.size, self.reach.size)
            out[:, 0] = same[:, ~self.is_hand].max(axis=1, initial=0.0)
            out[:, 1] = np.maximum(out[:, 1], same[:, self.is_hand].max(axis=1, initial=0.0))
        return np.maximum(out, 0.0)

    def _may_meet(self, p: np.ndarray, c: np.ndarray) -> np.ndarray:
        """(M, K): whether pair i's segment pair k may come within its reach at some samples."""
        gap = self.part_centre[c] - self.rest_centre[p]  # (M, K, 3)
        gap[..., 1] += self.lift_mean[p][:, None]
        room = self.part_radius[c] + self.rest_radius[p] + self.lift_spread[p][:, None] + self.reach
        return np.einsum("mki,mki->mk", gap, gap) < room * room

    def _segment_depths(self, p: np.ndarray, c: np.ndarray, k: np.ndarray) -> np.ndarray:
        """(n, S, S): segment pair ``k[i]``'s depth for parent clip ``p[i]``'s sample f and part
        clip ``c[i]``'s sample g."""
        part, rest = self.poses.part_xyz, self.poses.rest_xyz  # (3, N, S, rows) float32
        lift = self.poses.attach_y[p][:, :, None].astype(np.float32)  # (n, S, 1)

        def ends(side: np.ndarray, clips: np.ndarray, rows: np.ndarray, axis: int) -> Vec:
            x, y, z = (np.expand_dims(side[i][clips, :, rows], axis) for i in range(3))
            return x, y, z

        a0, a1 = (ends(part, c, self.part_ends[k, e], 1) for e in (0, 1))
        a0, a1 = (a0[0], a0[1] + lift, a0[2]), (a1[0], a1[1] + lift, a1[2])
        b0, b1 = (ends(rest, p, self.rest_ends[k, e], 2) for e in (0, 1))
        return self.reach[k][:, None, None] - segment_distance(a0, a1, b0, b1)


def _bounding_spheres(points: np.ndarray, ends: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per clip, a sphere around each segment's ends over all samples: centres (N, K, 3), radii (N, K)."""
    both = np.concatenate([points[:, :, ends[:, 0]], points[:, :, ends[:, 1]]], axis=1)  # (N, 2S, K, 3)
    centre = both.mean(axis=1)
    return centre, np.linalg.norm(both - centre[:, None], axis=-1).max(axis=1)


def _detached(part: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """Rows below the part that it leaves out (a layer's ``exclude``): at run time they hang from
    the part's joints with the parent clip's rotations, which world positions cannot compose, so
    their bones are not measured."""
    below = part.copy()
    for j in range(1, parents.size):  # parents come first (the head's top, last, hangs from the head)
        below[j] |= below[parents[j]]
    return below & ~part


def _near(a: np.ndarray, b: np.ndarray, capsules: Capsules) -> np.ndarray:
    """Bone pairs (rows of ends) that share a joint or touch through one bone: they always meet."""
    up = capsules.parents
    ends_a, ends_b = a[:, :, None], b[:, None, :]
    return ((ends_a == ends_b) | (up[ends_a] == ends_b) | (ends_a == up[ends_b])).any(axis=(1, 2))


@dataclass(frozen=True)
class WorstPoses:
    """For pictures of what the build flags: per pair its depths (M, 3), the measure furthest over
    (or nearest to) its bound, the composed pose there (M, J + 1, 3: in the parent's heading frame,
    facing +Z), and the two segments (rows of their ends, (M, 2, 2)) that go deepest in it (a
    hand as a point; for the floor, the lowest joint twice)."""

    depths: np.ndarray
    measure: np.ndarray
    poses: np.ndarray
    segments: np.ndarray
    capsules: Capsules


def worst_poses(graph: MultiLayerGraph, li: int, parents: np.ndarray, parts: np.ndarray,
                positions: Sequence[np.ndarray] | None = None) -> WorstPoses:
    """Each pair of ``parents`` x ``parts`` at its worst (:class:`WorstPoses`)."""
    positions = [c.positions() for c in graph.clips] if positions is None else positions
    height = graph.layers[graph.root_layer].connectivity.height
    capsules = Capsules.of(graph.skeleton, positions[0], height)
    poses = LayerPoses(graph, li, ClipSamples.of(graph, positions, capsules, height), capsules)
    measurer = LayerMeasure(poses, capsules, floor_height(graph, positions))
    depths, where = measurer.depths(parents, parts)
    depths = np.maximum(depths - measurer.captured(parts), 0.0)  # what the build stores
    n_s = poses.attach_y.shape[1]
    measure = np.argmax(depths / (np.array([BOUNDS[m] for m in MEASURES]) * height), axis=1)
    pick = where[np.arange(parents.size), measure]
    out = np.stack([poses.compose(parents[i : i + 1], parts[i : i + 1])[0, f // n_s, f % n_s]
                    for i, f in enumerate(pick.tolist())]) if parents.size else np.zeros((0, poses.part_rows.size, 3))
    segments = np.zeros((parents.size, 2, 2), dtype=np.int64)
    for i, pose in enumerate(out):
        if measure[i] == MEASURES.index("floor"):
            low = int(measurer.part_joints[np.argmin(pose[measurer.part_joints, 1])])
            segments[i] = low
            continue
        ends = [tuple(pose[e][:, axis] for axis in range(3)) for e in (*measurer.part_ends.T, *measurer.rest_ends.T)]
        depth = measurer.reach - segment_distance(*ends)
        depth[measurer.is_hand != (measure[i] == MEASURES.index("hand"))] = -np.inf
        k = int(np.argmax(depth))
        segments[i] = measurer.part_ends[k], measurer.rest_ends[k]
    return WorstPoses(depths, measure, out, segments, capsules)
