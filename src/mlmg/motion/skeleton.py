"""The joint tree, its channel layout, forward kinematics, and layers (named subtrees).

Joints are stored in BVH (depth-first) order, so a parent always comes before its children and
forward kinematics is one pass over the joints, vectorized over frames.
"""

from __future__ import annotations

import functools
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from mlmg.errors import MlmgError
from mlmg.motion import quat
from mlmg.names import NameIndex, did_you_mean

POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")
CHANNEL_NAMES = POSITION_CHANNELS + ROTATION_CHANNELS
BONE_TOLERANCE = 0.01  # bones of one skeleton in two files: the same length and direction within 1 %


@dataclass(frozen=True, eq=False)
class Skeleton:
    """A joint tree: names, parent indices (-1 for the root), rest offsets and BVH channels.

    Offsets and motion are Y-up inside mlmg; ``up`` is the axis that was up in the files the
    skeleton came from, which the BVH writer turns back to (mlmg.motion.axes)."""

    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    end_sites: tuple[tuple[tuple[float, float, float], ...], ...] = field(default=())
    up: str = "y"

    def __post_init__(self) -> None:
        if not self.end_sites:
            object.__setattr__(self, "end_sites", tuple(() for _ in self.names))
        n = len(self.names)
        parents = np.asarray(self.parents)
        if n == 0 or parents.shape != (n,) or len(self.channels) != n or len(self.end_sites) != n:
            raise MlmgError(f"a skeleton needs one parent, channel list and end-site list per joint ({n} joints)")
        if np.shape(self.offsets) != (n, 3):
            raise MlmgError(f"a skeleton needs (joints, 3) offsets, got shape {np.shape(self.offsets)}")
        # joints come in depth-first file order: the root first, every parent before its children
        # (FK and subtree walks rely on it, and it rules out cycles)
        if parents[0] != -1 or (n > 1 and not ((parents[1:] >= 0) & (parents[1:] < np.arange(1, n))).all()):
            raise MlmgError(
                "skeleton joints must be in depth-first order: joint 0 the root, each parent before its children"
            )

    @functools.cached_property
    def _child_lists(self) -> tuple[tuple[int, ...], ...]:
        order = np.argsort(self.parents[1:], kind="stable") + 1
        bounds = np.searchsorted(self.parents[order], np.arange(self.n_joints + 1))
        return tuple(tuple(int(c) for c in order[bounds[j] : bounds[j + 1]]) for j in range(self.n_joints))

    @functools.cached_property
    def depths(self) -> np.ndarray:
        """Each joint's number of ancestors (the root has 0)."""
        depth = np.zeros(self.n_joints, dtype=np.int64)
        for j in range(1, self.n_joints):
            depth[j] = depth[self.parents[j]] + 1
        return depth

    @functools.cached_property
    def _name_index(self) -> NameIndex:
        return NameIndex(self.names, "joint")

    @property
    def n_joints(self) -> int:
        return len(self.names)

    @property
    def n_channels(self) -> int:
        return sum(len(c) for c in self.channels)

    def index(self, name: str) -> int:
        """The index of a joint by name (exact first, then case-insensitive)."""
        try:
            return self.names.index(name)
        except ValueError:
            pass
        found = self._name_index.get(name)
        if found is None:
            raise MlmgError(f"no joint named {name!r} in the skeleton{did_you_mean(name, self.names)}")
        return found

    def children(self, joint: int) -> list[int]:
        return list(self._child_lists[joint])

    def subtree(self, root: int, exclude: Iterable[int] = ()) -> tuple[int, ...]:
        """Joints below and including ``root``; an excluded joint drops its whole subtree."""
        excluded = set(exclude)
        inside = np.zeros(self.n_joints, dtype=bool)
        inside[root] = root not in excluded
        for j in range(root + 1, self.n_joints):
            p = self.parents[j]
            inside[j] = p >= 0 and inside[p] and j not in excluded
        return tuple(int(j) for j in np.flatnonzero(inside))

    def depth_first(self) -> list[int]:
        """The joints in the order a BVH file lists them: each joint, then its children's subtrees
        in index order (the identity for a skeleton read from a file)."""
        order, stack = [], [0]
        while stack:
            j = stack.pop()
            order.append(j)
            stack.extend(reversed(self._child_lists[j]))
        return order

    def leaves(self) -> list[int]:
        has_child = np.bincount(self.parents[1:], minlength=self.n_joints) > 0
        return [int(j) for j in np.flatnonzero(~has_child)]

    def ancestors(self, joint: int) -> list[int]:
        """The chain from the root down to ``joint``, both included."""
        chain = [joint]
        while self.parents[chain[-1]] >= 0:
            chain.append(int(self.parents[chain[-1]]))
        return chain[::-1]

    def common_ancestor(self, joints: Iterable[int]) -> int:
        """The deepest joint whose subtree holds all of ``joints``."""
        chains = [self.ancestors(j) for j in joints]
        lca = chains[0][0]
        for level in zip(*chains, strict=False):
            if len(set(level)) != 1:
                break
            lca = level[0]
        return lca

    def pelvis(self) -> int:
        """The joint where legs and spine meet: the common ancestor of the figure's end joints.

        Root motion lives here in files (like Bandai's) whose root joint stands still.
        """
        return self.pelvis_chain[-1]

    @functools.cached_property
    def pelvis_chain(self) -> tuple[int, ...]:
        """The joints from the root down to the pelvis, both included; made once, as the run
        time moves the body by this chain every frame."""
        return tuple(self.ancestors(self._pelvis()))

    @functools.cached_property
    def figure(self) -> frozenset[int]:
        """The joints of the figure: the pelvis' subtree (not a root that stands still above it,
        nor a game rig's helpers hanging from the root beside it)."""
        return frozenset(self.subtree(self.pelvis()))

    def _pelvis(self) -> int:
        """The common ancestor of the figure's end joints.

        Game rigs hang helper joints from the root beside the figure (Unreal's ik_foot_root and
        ik_hand_root chains): end joints outside it, which would make the root the pelvis. A root
        branch is a helper when it holds no chain of three bones (every limb has a hip or shoulder
        offset, an upper and a lower bone) and the helpers are a small part of the rig."""
        leaves = self.leaves()
        lca = self.common_ancestor(leaves) if len(leaves) > 1 else 0
        if lca != 0:
            return lca
        bones = self._bones_below()
        nonzero = np.linalg.norm(self.offsets, axis=1) > 0
        limbs = [c for c in self.children(0) if bones[c] + nonzero[c] >= 3]
        if len(limbs) != 1:
            return lca
        figure = self.subtree(limbs[0])
        if 4 * (self.n_joints - 1 - len(figure)) > self.n_joints:
            return lca
        in_figure = set(figure)
        inside = [j for j in leaves if j in in_figure]
        return self.common_ancestor(inside) if len(inside) > 1 else limbs[0]

    @functools.cached_property
    def figure_weights(self) -> np.ndarray:
        """Per joint, its default weight in the distance's point clouds: 1, but 0 for helper joints
        outside the figure (:meth:`pelvis`), and the joints of a cluster (the fingers of a hand, the
        toes of a foot) share one weight among them.

        A game rig's IK helpers repeat the hands and feet, and 15 finger joints would make a hand
        weigh 16 times an elbow: transitions would be chosen for the hands. A cluster is what
        hangs below a joint with three or more branches, within a fifth of the figure's reach from
        the pelvis (a hand's length is about a sixth of it; a root on the floor does not count)."""
        weights = np.ones(self.n_joints)
        kept = self.figure | set(self.pelvis_chain)
        weights[[j for j in range(self.n_joints) if j not in kept]] = 0.0
        reach = self.reach
        farthest = reach.copy()  # bone length from the root to the farthest joint below
        for j in range(self.n_joints - 1, 0, -1):
            farthest[self.parents[j]] = max(farthest[self.parents[j]], farthest[j])
        short = 0.2 * (farthest[self.pelvis()] - reach[self.pelvis()])
        for j in range(self.n_joints):
            below = list(self.subtree(j)[1:])
            cluster = len(self.children(j)) >= 3 and farthest[j] - reach[j] <= short and weights[j] > 0
            if cluster and (weights[below] == 1.0).all():  # the outermost cluster joint shares for all
                weights[below] = 1.0 / len(below)
        return weights

    @functools.cached_property
    def reach(self) -> np.ndarray:
        """Per joint, the summed length of the bones from the root down to it."""
        bone = np.linalg.norm(self.offsets, axis=1)
        reach = np.zeros(self.n_joints)
        for j in range(1, self.n_joints):
            reach[j] = reach[self.parents[j]] + bone[j]
        return reach

    def _bones_below(self) -> np.ndarray:
        """Per joint, the most bones of non-zero length on one chain from it down to an end joint."""
        nonzero = np.linalg.norm(self.offsets, axis=1) > 0
        count = np.zeros(self.n_joints, dtype=np.int64)
        for j in range(self.n_joints - 1, 0, -1):  # children come after their parents
            p = self.parents[j]
            count[p] = max(count[p], count[j] + int(nonzero[j]))
        return count

    def rotation_order(self, joint: int) -> str:
        """Euler axes of the joint's rotation channels in file order, e.g. ``"ZXY"``."""
        return "".join(c[0] for c in self.channels[joint] if c in ROTATION_CHANNELS)

    def rest_positions(self) -> np.ndarray:
        """World positions of the joints in the rest pose (offsets only), shape (J, 3)."""
        pos = np.zeros((self.n_joints, 3))
        for j in range(self.n_joints):
            p = self.parents[j]
            pos[j] = self.offsets[j] + (pos[p] if p >= 0 else 0.0)
        return pos

    def difference(self, other: Skeleton) -> str | None:
        """``None`` if both skeletons are the same, else the first joint that differs and how.

        Offsets of joints whose position channels replace them are not compared: files of one
        set often store the first frame there. Other offsets are the same within ``BONE_TOLERANCE``
        of the bone's length (plus a hair of the skeleton's size, for zero-length bones), in
        whatever unit the files use: takes of one figure differ by calibration noise.
        """
        hair = 1e-4 * max(float(np.linalg.norm(self.offsets, axis=1).max()), np.finfo(float).tiny)
        for j in range(max(self.n_joints, other.n_joints)):
            if j >= self.n_joints or j >= other.n_joints:
                extra = self.names[j] if j < self.n_joints else other.names[j]
                return f"joint {extra!r} is present in only one of them (joint #{j})"
            if self.names[j] != other.names[j]:
                return f"joint #{j} is {self.names[j]!r} in one and {other.names[j]!r} in the other"
            if self.parents[j] != other.parents[j]:
                return f"joint {self.names[j]!r} has different parents"
            if self.channels[j] != other.channels[j]:
                return (
                    f"joint {self.names[j]!r} has channels {' '.join(self.channels[j])} in one "
                    f"and {' '.join(other.channels[j])} in the other"
                )
            replaced = all(c in self.channels[j] for c in POSITION_CHANNELS)
            a, b = self.offsets[j], other.offsets[j]
            bone = max(float(np.linalg.norm(a)), float(np.linalg.norm(b)))
            if not replaced and float(np.linalg.norm(a - b)) > BONE_TOLERANCE * bone + hair:
                return (
                    f"joint {self.names[j]!r} has offset {self.offsets[j].tolist()} in one "
                    f"and {other.offsets[j].tolist()} in the other"
                )
        return None


def forward_kinematics(
    skeleton: Skeleton, rotations: np.ndarray, translations: np.ndarray, only: Iterable[int] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """World rotation matrices (F, J, 3, 3) and positions (F, J, 3) from local quaternions.

    ``rotations`` are local quaternions (F, J, 4) in scipy's (x, y, z, w) order and
    ``translations`` the local joint translations (F, J, 3): the offset, or the position channels
    where a joint has them. ``only``: just these joints and their ancestors (the rows of the
    others are NaN), for a caller that needs a few joints of a long clip.
    """
    n_frames, n_joints = rotations.shape[:2]
    if only is None:
        return world_transforms(skeleton, rotations, translations, range(n_joints))
    joints = with_ancestors(skeleton, only)
    world_rot, world_pos = np.full((n_frames, n_joints, 3, 3), np.nan), np.full((n_frames, n_joints, 3), np.nan)
    world_rot[:, joints], world_pos[:, joints] = world_transforms(skeleton, rotations, translations, joints)
    return world_rot, world_pos


def with_ancestors(skeleton: Skeleton, joints: Iterable[int]) -> list[int]:
    """``joints`` and all their ancestors, in skeleton order (every parent before its children)."""
    return sorted({a for j in joints for a in skeleton.ancestors(int(j))})


def world_transforms(
    skeleton: Skeleton, rotations: np.ndarray, translations: np.ndarray, joints: Sequence[int]
) -> tuple[np.ndarray, np.ndarray]:
    """World rotation matrices (F, K, 3, 3) and positions (F, K, 3) of the K ``joints`` only, in
    their order (from :func:`with_ancestors`: each joint's parent comes before it), so a few
    joints of many frames take memory for those joints alone."""
    column = {j: i for i, j in enumerate(joints)}
    every = len(column) == rotations.shape[1] and all(column.get(j) == j for j in range(rotations.shape[1]))
    local = quat.to_matrix(rotations if every else rotations[:, list(joints)])
    world_rot, world_pos = np.empty_like(local), np.empty((rotations.shape[0], len(column), 3))
    for i, j in enumerate(joints):
        p = skeleton.parents[j]
        if p < 0:
            world_rot[:, i] = local[:, i]
            world_pos[:, i] = translations[:, j]
        else:
            k = column[int(p)]
            # einsum, not `@`: a stack of 3 x 3 products goes to BLAS, whose kernel (and so the
            # last bits of every position) depends on the CPU; einsum's sums of three are fixed
            world_rot[:, i] = np.einsum("fab,fbc->fac", world_rot[:, k], local[:, i])
            world_pos[:, i] = world_pos[:, k] + np.einsum("fab,fb->fa", world_rot[:, k], translations[:, j])
    return world_rot, world_pos


@dataclass(frozen=True)
class Layer:
    """A named body part: the subtree of ``root`` less any excluded subtrees."""

    name: str
    root: str
    joints: tuple[int, ...]
    exclude: tuple[str, ...] = ()

    @classmethod
    def from_root(cls, skeleton: Skeleton, name: str, root: str, exclude: Sequence[str] = ()) -> Layer:
        root_index = skeleton.index(root)
        excluded = [skeleton.index(e) for e in exclude]
        joints = skeleton.subtree(root_index, excluded)
        if not joints:
            raise MlmgError(f"layer {name!r} has no joints left after its exclusions")
        return cls(name=name, root=skeleton.names[root_index], joints=joints, exclude=tuple(exclude))

    def contains(self, other: Layer) -> bool:
        """True if every joint of ``other`` is one of ours (the thesis' nesting rule)."""
        return set(other.joints) <= set(self.joints)

    def overlaps(self, other: Layer) -> bool:
        return bool(set(self.joints) & set(other.joints))


def _side(skeleton: Skeleton, joint: int, rest: np.ndarray) -> str:
    """'Left' or 'Right' from the joint's name, else from which side of the body it rests on."""
    name = skeleton.names[joint]
    tokens = {t.lower() for t in re.split(r"[_.\-:\s]+", name)}
    for side, short in (("Left", "l"), ("Right", "r")):
        if side.lower() in name.lower() or short in tokens or re.match(rf"^{short}[A-Z]", name):
            return side
    return "Left" if rest[joint, 0] > rest[0, 0] else "Right"


def guess_layers(skeleton: Skeleton, pose: np.ndarray | None = None) -> list[tuple[str, str]]:
    """Layer names and root joints read off the topology: full body, upper body, each arm.

    ``pose`` is a (J, 3) world pose to read "up" and "left" from (a clip's first frame); the
    rest pose of offsets is used without one, but many files (Bandai's among them) lay their
    bones along X at rest.

    The pelvis is the lowest common ancestor of all end joints; the upper body is its branch
    with the most end joints; the head is the upper body's end joint nearest its root, and the
    arms branch off the upper body's lowest common ancestor of its end joints, beside the head.
    """
    rest = skeleton.rest_positions() if pose is None else pose
    layers = [("Full-Body", skeleton.names[0])]
    leaves = skeleton.leaves()
    if len(leaves) < 3:
        return layers
    pelvis = skeleton.pelvis()
    # the upper body is the pelvis' branch with the most end joints (head and hands beat a leg)
    branches = skeleton.children(pelvis)
    branch_of = np.full(skeleton.n_joints, -1)  # the pelvis child each joint hangs from, in one pass
    branch_of[branches] = branches
    for j in range(pelvis + 1, skeleton.n_joints):
        if branch_of[j] < 0:
            branch_of[j] = branch_of[skeleton.parents[j]]
    ends: dict[int, list[int]] = {b: [] for b in branches}
    for j in leaves:
        if branch_of[j] >= 0:
            ends[int(branch_of[j])].append(j)
    upper_root = max(branches, key=lambda b: (len(ends[b]), np.mean(rest[ends[b], 1])))
    upper = set(skeleton.subtree(upper_root))
    if len(upper) == skeleton.n_joints or len(ends[upper_root]) < 2:
        return layers
    layers.append(("Upper-Body", skeleton.names[upper_root]))
    # the head's chain is the shortest from the upper body's root (arms have more joints); a
    # waving hand may be higher than the head, so height only breaks ties
    head = min(ends[upper_root], key=lambda j: (skeleton.depths[j], -rest[j, 1]))
    head_chain = skeleton.ancestors(head)
    chest = skeleton.common_ancestor(ends[upper_root])
    for child in skeleton.children(chest):
        if child in head_chain:
            continue
        layers.append((f"{_side(skeleton, child, rest)}-Arm", skeleton.names[child]))
    names = [n for n, _ in layers]
    if len(set(names)) != len(names):  # both arms guessed on one side: number them instead
        arms = [layer for layer in layers if layer[0].endswith("-Arm")]
        layers = [layer for layer in layers if not layer[0].endswith("-Arm")]
        layers += [(f"Arm-{i + 1}", root) for i, (_, root) in enumerate(arms)]
    return layers

