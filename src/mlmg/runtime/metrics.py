"""Quality of synthesized motion: transition error, foot skating, velocity jumps at blends.

Thresholds in centimetres are for a 170 cm figure and scale with the skeleton's height, so the
numbers mean the same for a file in metres or inches.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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

    def as_dict(self) -> dict:
        return {k: (round(v, 4) if isinstance(v, float) else v) for k, v in self.__dict__.items()}


def foot_joints(skeleton: Skeleton, pose: np.ndarray) -> list[int]:
    """The two lowest end joints in a pose (toes or feet): what touches the ground."""
    leaves = skeleton.leaves()
    return sorted(leaves, key=lambda j: pose[j, 1])[:2]


def figure_height(positions: np.ndarray) -> float:
    """Median head-to-ground span of the figure over the frames (robust to crouches)."""
    span = positions[..., 1].max(axis=1) - positions[..., 1].min(axis=1)
    return float(np.median(span)) or 1.0


def foot_skating_ratio(
    positions: np.ndarray, feet: list[int], fps: float, height_cm: float = 5.0, slide_cm: float = 2.5
) -> float:
    """Share of frames with a foot low (under ``height_cm`` above the ground) that slides more
    than ``slide_cm`` per frame (both for a 170 cm figure; ``fps`` 30 is the reference rate)."""
    scale = figure_height(positions) / REFERENCE_HEIGHT_CM * 1.15  # head joint sits below the top
    feet_pos = positions[:, feet]
    ground = np.percentile(feet_pos[..., 1], 2)
    low = (feet_pos[1:, :, 1] - ground) < height_cm * scale
    slide = np.linalg.norm(np.diff(feet_pos[..., [0, 2]], axis=0), axis=-1) * (fps / 30.0)
    skating = low & (slide > slide_cm * scale)
    return float(skating.sum() / max(low.sum(), 1))


def velocity_jumps(positions: np.ndarray, fps: float) -> np.ndarray:
    """Per frame (from the second on), the mean over joints of |v(t) - v(t-1)|, units per second."""
    velocity = np.diff(positions, axis=0) * fps
    return np.linalg.norm(np.diff(velocity, axis=0), axis=-1).mean(axis=1)


def evaluate(
    skeleton: Skeleton,
    rotations: np.ndarray,
    translations: np.ndarray,
    fps: float,
    transition_rms: list[float],
    boundary_frames: list[int],
) -> Metrics:
    """Metrics of a synthesized pose stream; ``boundary_frames`` are where blends start or end."""
    _, positions = forward_kinematics(skeleton, rotations, translations)
    feet = foot_joints(skeleton, positions[0])
    jumps = velocity_jumps(positions, fps)
    idx = np.array([f - 1 for f in boundary_frames if 1 <= f - 1 < jumps.size], dtype=np.int64)
    mask = np.zeros(jumps.size, dtype=bool)
    mask[idx] = True
    rms = np.array(transition_rms) if transition_rms else np.zeros(0)
    return Metrics(
        frames=int(rotations.shape[0]),
        transitions=len(transition_rms),
        transition_rms_mean=float(rms.mean()) if rms.size else 0.0,
        transition_rms_max=float(rms.max()) if rms.size else 0.0,
        foot_skating_ratio=foot_skating_ratio(positions, feet, fps),
        velocity_jump_boundary=float(jumps[mask].mean()) if mask.any() else 0.0,
        velocity_jump_elsewhere=float(jumps[~mask].mean()) if (~mask).any() else 0.0,
    )


def source_foot_skating(skeleton: Skeleton, clips: list) -> float:
    """The same foot-skating ratio over the captured clips themselves, weighted by length: the
    level a synthesized run should be compared with (toes roll and slide a little in any take)."""
    low_slides = []
    for clip in clips:
        positions = clip.positions()
        feet = foot_joints(skeleton, positions[0])
        low_slides.append((foot_skating_ratio(positions, feet, clip.fps), clip.n_frames))
    total = sum(n for _, n in low_slides)
    return float(sum(r * n for r, n in low_slides) / max(total, 1))
