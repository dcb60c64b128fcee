"""Quality of synthesized motion: transition error, foot skating, velocity jumps at blends.

Thresholds in centimetres are for a 170 cm figure and scale with the skeleton's height, so the
numbers mean the same for a file in metres or inches.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mlmg.motion.feet import find_legs
from mlmg.motion.skeleton import Skeleton, forward_kinematics

REFERENCE_HEIGHT_CM = 170.0


@dataclass
class Metrics:
    frames: int
    transitions: int
    transition_rms_mean: float
    transition_rms_max: float
    foot_skating_ratio: float
    velocity_jump_boundary: float  # mean over blend boundaries, units per second
    velocity_jump_elsewhere: float  # the same statistic over all other frames, for scale
    velocity_jump_in_blends: float  # mean over every frame a blend moves (see blend_jumps)
    velocity_jump_around_blends: float  # ... and over the unblended frames next to those
    foot_skating_per_foot: dict[str, float]  # the ratio for each foot joint, by name
    skating_in_blends: float  # share of the skating frames that fall inside a blend
    loop_repeat_share: float  # share of transitions that repeat one of the three before them

    def as_dict(self) -> dict:
        def rounded(v: object) -> object:
            if isinstance(v, dict):
                return {k: rounded(x) for k, x in v.items()}
            return round(v, 4) if isinstance(v, float) else v

        return {k: rounded(v) for k, v in self.__dict__.items()}


def foot_joints(skeleton: Skeleton, pose: np.ndarray) -> list[int]:
    """The legs' toes, what touches the ground; for a skeleton without legs, the two lowest end
    joints in a pose (a game rig's IK helpers may lie lower than its toes)."""
    legs = find_legs(skeleton)
    if len(legs) >= 2:
        return sorted(leg.toe for leg in legs)
    return sorted(skeleton.leaves(), key=lambda j: pose[j, 1])[:2]


def figure_height(positions: np.ndarray) -> float:
    """Median head-to-ground span of the figure over the frames (robust to crouches)."""
    span = positions[..., 1].max(axis=1) - positions[..., 1].min(axis=1)
    return float(np.median(span)) or 1.0


def skating_frames(
    positions: np.ndarray, feet: list[int], fps: float, height_cm: float = 5.0, slide_cm: float = 2.5
) -> tuple[np.ndarray, np.ndarray]:
    """(frames - 1, feet) masks: the foot is low (under ``height_cm`` above the ground), and it is
    low and slides more than ``slide_cm`` per frame (both for a 170 cm figure at 30 fps)."""
    scale = figure_height(positions) / REFERENCE_HEIGHT_CM * 1.15  # head joint sits below the top
    feet_pos = positions[:, feet]
    ground = np.percentile(feet_pos[..., 1], 2)
    low = (feet_pos[1:, :, 1] - ground) < height_cm * scale
    slide = np.linalg.norm(np.diff(feet_pos[..., [0, 2]], axis=0), axis=-1) * (fps / 30.0)
    return low, low & (slide > slide_cm * scale)


def foot_skating_ratio(positions: np.ndarray, feet: list[int], fps: float) -> float:
    """Share of the frames with a foot low in which it slides (see :func:`skating_frames`)."""
    low, skating = skating_frames(positions, feet, fps)
    return float(skating.sum() / max(low.sum(), 1))


def velocity_jumps(positions: np.ndarray, fps: float) -> np.ndarray:
    """Per frame (from the second on), the mean over joints of |v(t) - v(t-1)|, units per second."""
    velocity = np.diff(positions, axis=0) * fps
    return np.linalg.norm(np.diff(velocity, axis=0), axis=-1).mean(axis=1)


def blend_jumps(jumps: np.ndarray, blend_frames: np.ndarray) -> tuple[float, float]:
    """(in blends, around them): the mean velocity jump over the frames whose jump a blend moves
    (each run of blended frames and the frame either side of it), and the motion's own level beside
    those runs (per run, the mean of the unblended frames before it and of those after it, as many
    either side as the run is long, the two sides weighing alike), weighted by the runs' lengths.
    A run without unblended frames on both sides (at the start or end of the output) is left out.

    The boundary statistic of :func:`evaluate` compares the few frames where blends start and end
    with every other frame of a run: a run that walks, then stands, samples its boundaries in the
    walk and the rest mostly in the stand, and a C2 blend is smoothest at its ends (its extra
    acceleration lies inside). This one compares each blend with the motion right beside it."""
    touched = np.zeros(jumps.size, dtype=bool)  # jumps[i] is centred on frame i + 1
    blended = np.flatnonzero(blend_frames)
    for d in (-2, -1, 0):
        at = blended + d
        touched[at[(at >= 0) & (at < jumps.size)]] = True
    padded = np.concatenate([[False], touched, [False]])
    inside, beside, frames = 0.0, 0.0, 0
    for s, e in zip(np.flatnonzero(~padded[:-1] & padded[1:]), np.flatnonzero(padded[:-1] & ~padded[1:]), strict=True):
        lo, hi = max(0, s - (e - s)), e + (e - s)
        before, after = jumps[lo:s][~touched[lo:s]], jumps[e:hi][~touched[e:hi]]
        if before.size and after.size:
            inside += float(jumps[s:e].sum())
            beside += (e - s) * 0.5 * float(before.mean() + after.mean())
            frames += e - s
    return (inside / frames, beside / frames) if frames else (0.0, 0.0)


def evaluate(
    skeleton: Skeleton,
    rotations: np.ndarray,
    translations: np.ndarray,
    fps: float,
    transition_rms: list[float],
    boundary_frames: list[int],
    blend_frames: np.ndarray | None = None,
    edges: list[tuple[int, int]] | None = None,
) -> Metrics:
    """Metrics of a synthesized pose stream; ``boundary_frames`` are where blends start or end,
    ``blend_frames`` a mask of the frames inside one, ``edges`` the (layer, transition) pairs in the order taken."""
    _, positions = forward_kinematics(skeleton, rotations, translations)
    feet = foot_joints(skeleton, positions[0])
    low, skating = skating_frames(positions, feet, fps)
    in_blend = np.zeros(rotations.shape[0], dtype=bool) if blend_frames is None else blend_frames
    skating_frame = skating.any(axis=1)
    taken = edges or []
    repeats = sum(1 for i, e in enumerate(taken) if e in taken[max(0, i - 3) : i])
    jumps = velocity_jumps(positions, fps)
    idx = np.array([f - 1 for f in boundary_frames if 1 <= f - 1 < jumps.size], dtype=np.int64)
    mask = np.zeros(jumps.size, dtype=bool)
    mask[idx] = True
    rms = np.array(transition_rms) if transition_rms else np.zeros(0)
    in_blends, around_blends = blend_jumps(jumps, in_blend[: jumps.size + 2])
    return Metrics(
        frames=int(rotations.shape[0]),
        transitions=len(transition_rms),
        transition_rms_mean=float(rms.mean()) if rms.size else 0.0,
        transition_rms_max=float(rms.max()) if rms.size else 0.0,
        foot_skating_ratio=float(skating.sum() / max(low.sum(), 1)),
        velocity_jump_boundary=float(jumps[mask].mean()) if mask.any() else 0.0,
        velocity_jump_elsewhere=float(jumps[~mask].mean()) if (~mask).any() else 0.0,
        velocity_jump_in_blends=in_blends,
        velocity_jump_around_blends=around_blends,
        foot_skating_per_foot={
            skeleton.names[f]: float(skating[:, i].sum() / max(low[:, i].sum(), 1)) for i, f in enumerate(feet)
        },
        skating_in_blends=float((skating_frame & in_blend[1:]).sum() / max(skating_frame.sum(), 1)),
        loop_repeat_share=repeats / max(len(taken), 1),
    )


def source_foot_skating(skeleton: Skeleton, clips: list, frames_played: np.ndarray | None = None) -> float:
    """The same foot-skating ratio over the captured clips themselves: the level a synthesized
    run should be compared with (toes roll and slide a little in any take). Clips weigh by their
    length, or by ``frames_played`` (how many frames of a run each clip gave): a run of mostly
    running should be held to the runs' level, not to the whole library's."""
    weights = np.array([c.n_frames for c in clips], dtype=float) if frames_played is None else frames_played
    total, ratio = 0.0, 0.0
    for clip, weight in zip(clips, weights, strict=True):
        if weight <= 0:
            continue
        positions = clip.positions()
        ratio += weight * foot_skating_ratio(positions, foot_joints(skeleton, positions[0]), clip.fps)
        total += weight
    return float(ratio / max(total, 1.0))
