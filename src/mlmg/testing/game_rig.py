"""A game engine's rig made from a Bandai clip, shaped like Unreal's mannequin: what a user who
exports from an engine brings. Each step adds one thing such rigs have and keeps the original
joints moving exactly as before:

- :func:`unreal_names`: the mannequin's joint names (pelvis, spine_01, thigh_l, ball_l, ...);
- :func:`with_twist_joints`: a twist joint half way along each limb bone, an end joint mid-limb;
- :func:`with_fingers`: five three-bone fingers a hand, curling, 30 joints near the hands;
- :func:`with_ik_helpers`: ik_foot_root and ik_hand_root chains hanging from the root beside the
  figure, following the feet and hands (end joints outside the figure).

:func:`game_rig` does all four: Bandai's 22 joints become 67. :func:`with_root_motion` moves the
motion onto the root joint, as engines export root motion; :func:`hips_root` drops Bandai's static
root and :func:`mixamo_names` renames the joints, as Mixamo's rigs have them.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.spatial.transform import Rotation

from mlmg.motion import quat
from mlmg.motion.clip import Clip
from mlmg.motion.skeleton import Skeleton, forward_kinematics

UNREAL_NAMES = {
    "joint_Root": "root", "Hips": "pelvis", "Spine": "spine_01", "Chest": "spine_02", "Neck": "neck_01",
    "Head": "head", "Shoulder_L": "clavicle_l", "UpperArm_L": "upperarm_l", "LowerArm_L": "lowerarm_l",
    "Hand_L": "hand_l", "Shoulder_R": "clavicle_r", "UpperArm_R": "upperarm_r", "LowerArm_R": "lowerarm_r",
    "Hand_R": "hand_r", "UpperLeg_L": "thigh_l", "LowerLeg_L": "calf_l", "Foot_L": "foot_l", "Toes_L": "ball_l",
    "UpperLeg_R": "thigh_r", "LowerLeg_R": "calf_r", "Foot_R": "foot_r", "Toes_R": "ball_r",
}  # fmt: skip
FINGERS = ("thumb", "index", "middle", "ring", "pinky")
ROTATIONS = ("Zrotation", "Xrotation", "Yrotation")
SIX = ("Xposition", "Yposition", "Zposition", *ROTATIONS)


class _Rig:
    """A clip's skeleton and motion as lists that joints are appended to (parents first)."""

    def __init__(self, clip: Clip):
        sk = clip.skeleton
        self.clip = clip
        self.names, self.parents = list(sk.names), list(sk.parents)
        self.offsets, self.channels = list(sk.offsets), list(sk.channels)
        self.ends = [list(e) for e in sk.end_sites]
        self.rotations = [clip.rotations[:, j] for j in range(sk.n_joints)]
        self.translations = [clip.translations[:, j] for j in range(sk.n_joints)]

    def index(self, name: str) -> int:
        return self.names.index(name)

    def add(self, name: str, parent: int, offset, rotation=None, translation=None, channels=ROTATIONS) -> int:  # noqa: ANN001
        n = self.clip.n_frames
        self.names.append(name)
        self.parents.append(parent)
        self.offsets.append(np.asarray(offset, float))
        self.channels.append(channels)
        self.ends.append([])
        self.rotations.append(np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)) if rotation is None else rotation)
        self.translations.append(np.tile(self.offsets[-1], (n, 1)) if translation is None else translation)
        return len(self.names) - 1

    def end(self, joint: int) -> None:
        """Give ``joint`` an end site a quarter of its bone past it, as exporters write leaves."""
        self.ends[joint] = [tuple(0.25 * self.offsets[joint])]

    def clip_made(self) -> Clip:
        sk = self.clip.skeleton
        skeleton = Skeleton(tuple(self.names), np.array(self.parents), np.array(self.offsets), tuple(self.channels),
                            tuple(tuple(e) for e in self.ends), sk.up)  # fmt: skip
        return Clip(skeleton, np.stack(self.rotations, 1), np.stack(self.translations, 1), self.clip.fps,
                    name=self.clip.name)  # fmt: skip


def unreal_names(clip: Clip) -> Clip:
    sk = clip.skeleton
    skeleton = replace(sk, names=tuple(UNREAL_NAMES.get(n, n) for n in sk.names))
    return replace(clip, skeleton=skeleton, channel_values=None)


def with_twist_joints(clip: Clip) -> Clip:
    rig = _Rig(clip)
    for side in "lr":
        for bone, child in (("upperarm", "lowerarm"), ("lowerarm", "hand"), ("thigh", "calf"), ("calf", "foot")):
            half = 0.5 * rig.offsets[rig.index(f"{child}_{side}")]
            rig.end(rig.add(f"{bone}_twist_01_{side}", rig.index(f"{bone}_{side}"), half))
    return rig.clip_made()


def with_fingers(clip: Clip) -> Clip:
    """Fingers along the forearm's direction, spread across it, curling 10-40 degrees out of phase."""
    rig = _Rig(clip)
    t = np.arange(clip.n_frames) / clip.fps
    for side in "lr":
        hand = rig.index(f"hand_{side}")
        rig.ends[hand] = []
        along = rig.offsets[hand] / np.linalg.norm(rig.offsets[hand])
        across = np.cross(along, [0.0, 1.0, 0.0])
        across /= np.linalg.norm(across)
        bend = np.cross(along, across)
        for f, finger in enumerate(FINGERS):
            curl = np.radians(25.0 + 15.0 * np.sin(2 * np.pi * t / 1.7 + f))[:, None]
            joint = rig.add(f"{finger}_01_{side}", hand, 7.0 * along + (f - 2) * 1.8 * across)
            for k in (2, 3):
                joint = rig.add(f"{finger}_0{k}_{side}", joint, 3.0 * along, quat.from_rotvec(curl * bend))
            rig.end(joint)
    return rig.clip_made()


def with_ik_helpers(clip: Clip) -> Clip:
    """root -> ik_foot_root -> ik_foot_l/r and root -> ik_hand_root -> ik_hand_gun -> ik_hand_l/r,
    each helper keyed every frame onto its foot or hand (the gun onto the right hand)."""
    rig = _Rig(clip)
    world_r, world_p = forward_kinematics(clip.skeleton, clip.rotations, clip.translations)
    world_q = Rotation.from_matrix(world_r.reshape(-1, 3, 3)).as_quat().reshape(clip.n_frames, -1, 4)
    root_q, root_r, root_p = world_q[:, 0], world_r[:, 0], world_p[:, 0]

    def under(frame_q: np.ndarray, frame_r: np.ndarray, frame_p: np.ndarray, joint: str) -> tuple:
        """The local rotation and translation that put a helper on ``joint`` under a frame."""
        j = rig.index(joint)
        local_p = np.einsum("fba,fb->fa", frame_r, world_p[:, j] - frame_p)
        return quat.multiply(quat.conjugate(frame_q), world_q[:, j]), local_p

    foot_root = rig.add("ik_foot_root", 0, np.zeros(3), channels=SIX)
    for side in "lr":
        r, p = under(root_q, root_r, root_p, f"foot_{side}")
        rig.end(rig.add(f"ik_foot_{side}", foot_root, p[0], r, p, SIX))
    hand_root = rig.add("ik_hand_root", 0, np.zeros(3), channels=SIX)
    r, p = under(root_q, root_r, root_p, "hand_r")
    gun = rig.add("ik_hand_gun", hand_root, p[0], r, p, SIX)
    gun_q = quat.multiply(root_q, r)
    gun_p = root_p + np.einsum("fab,fb->fa", root_r, p)
    for side in "lr":
        r, p = under(gun_q, quat.to_matrix(gun_q), gun_p, f"hand_{side}")
        rig.end(rig.add(f"ik_hand_{side}", gun, p[0], r, p, SIX))
    return rig.clip_made()


def game_rig(clip: Clip) -> Clip:
    for step in (unreal_names, with_twist_joints, with_fingers, with_ik_helpers):
        clip = step(clip)
    return clip


def with_root_motion(clip: Clip) -> Clip:
    """The root joint carries the motion as engines extract it: the pelvis' ground position and
    heading every frame (Bandai's root stands still at the origin), the pelvis under it."""
    sk = clip.skeleton
    pelvis = sk.pelvis()
    assert sk.parents[pelvis] == 0, "the pelvis hangs from the root"
    world_r, world_p = forward_kinematics(sk, clip.rotations, clip.translations, only=[pelvis])
    world_q = Rotation.from_matrix(world_r[:, pelvis]).as_quat()
    root_q = quat.about_y(quat.yaw(world_q))
    root_p = world_p[:, pelvis] * np.array([1.0, 0.0, 1.0])
    rotations, translations = clip.rotations.copy(), clip.translations.copy()
    rotations[:, 0], translations[:, 0] = root_q, root_p
    rotations[:, pelvis] = quat.multiply(quat.conjugate(root_q), world_q)
    translations[:, pelvis] = np.einsum("fba,fb->fa", quat.to_matrix(root_q), world_p[:, pelvis] - root_p)
    return replace(clip, rotations=rotations, translations=translations, channel_values=None)


def hips_root(clip: Clip) -> Clip:
    """The Hips as the root joint, as CMU's and Mixamo's files have it: Bandai's static root joint
    dropped, its transform folded into the Hips'."""
    sk = clip.skeleton
    r0, t0 = clip.rotations[:, 0], clip.translations[:, 0]
    rotations, translations = clip.rotations[:, 1:].copy(), clip.translations[:, 1:].copy()
    rotations[:, 0] = quat.multiply(r0, rotations[:, 0])
    translations[:, 0] = t0 + np.einsum("fab,fb->fa", quat.to_matrix(r0), translations[:, 0])
    parents = np.concatenate([[-1], sk.parents[2:] - 1])
    skeleton = Skeleton(sk.names[1:], parents, sk.offsets[1:], sk.channels[1:], sk.end_sites[1:], sk.up)
    return Clip(skeleton, rotations, translations, clip.fps, name=clip.name)


MIXAMO_SIDES = {"l": "Left", "r": "Right"}
MIXAMO_LIMBS = {"clavicle": "Shoulder", "upperarm": "Arm", "lowerarm": "ForeArm", "hand": "Hand", "thigh": "UpLeg",
                "calf": "Leg", "foot": "Foot", "ball": "ToeBase"}  # fmt: skip
MIXAMO_MIDDLE = {"pelvis": "Hips", "spine_01": "Spine", "spine_02": "Spine1", "neck_01": "Neck", "head": "Head"}


def _mixamo_name(name: str) -> str:
    """An Unreal-style name as Mixamo's rigs have it, with their ``mixamorig:`` namespace."""
    parts = name.split("_")
    if name in MIXAMO_MIDDLE:
        base = MIXAMO_MIDDLE[name]
    elif len(parts) == 2 and parts[0] in MIXAMO_LIMBS:
        base = MIXAMO_SIDES[parts[1]] + MIXAMO_LIMBS[parts[0]]
    elif len(parts) == 3 and parts[0] in FINGERS:  # index_02_l -> LeftHandIndex2
        base = f"{MIXAMO_SIDES[parts[2]]}Hand{parts[0].capitalize()}{int(parts[1])}"
    else:
        base = name
    return f"mixamorig:{base}"


def mixamo_names(clip: Clip) -> Clip:
    """Mixamo's joint names (``mixamorig:LeftHandIndex2``) for a clip with Unreal-style names."""
    sk = clip.skeleton
    return replace(clip, skeleton=replace(sk, names=tuple(_mixamo_name(n) for n in sk.names)), channel_values=None)
