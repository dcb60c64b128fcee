"""A motion clip: per-frame local rotations and translations on a skeleton, with name and tags."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from mlmg.errors import BVHError
from mlmg.motion.skeleton import Layer, Skeleton, forward_kinematics


@dataclass(eq=False)
class Clip:
    """One take of motion.

    ``rotations`` (F, J, 4) are local quaternions in scipy (x, y, z, w) order; ``translations``
    (F, J, 3) are the local joint translations: the skeleton offset, or the joint's position
    channels where it has them (they *replace* the offset, as the BVH format means).
    ``channel_values`` keeps the numbers exactly as read from a file, so an unchanged clip is
    written back bit for bit instead of through a lossy Euler round trip.
    """

    skeleton: Skeleton
    rotations: np.ndarray
    translations: np.ndarray
    fps: float
    name: str = "clip"
    tags: tuple[str, ...] = ()
    source: str | None = None
    channel_values: np.ndarray | None = field(default=None, repr=False)

    @property
    def n_frames(self) -> int:
        return int(self.rotations.shape[0])

    @property
    def duration(self) -> float:
        return self.n_frames / self.fps

    def global_transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """World rotation matrices (F, J, 3, 3) and positions (F, J, 3)."""
        return forward_kinematics(self.skeleton, self.rotations, self.translations)

    def positions(self) -> np.ndarray:
        """World joint positions (F, J, 3) by forward kinematics, vectorized over frames."""
        return self.global_transforms()[1]

    def frames(self, start: int, stop: int) -> Clip:
        """A sub-clip of frames [start, stop), sharing nothing with this one."""
        values = None if self.channel_values is None else self.channel_values[start:stop].copy()
        return Clip(
            skeleton=self.skeleton,
            rotations=self.rotations[start:stop].copy(),
            translations=self.translations[start:stop].copy(),
            fps=self.fps,
            name=self.name,
            tags=self.tags,
            source=self.source,
            channel_values=values,
        )


def cloud_mask(skeleton: Skeleton, layer: Layer) -> np.ndarray:
    """Which of a layer's joints belong in its point cloud.

    Joints above the pelvis (a root joint that stays at the origin while the pelvis carries the
    motion, as in Bandai's files) are not part of the body: their offset to the body grows as
    the character walks away, and would swamp every distance.
    """
    carriers = set(skeleton.pelvis_chain[:-1])
    return np.array([j not in carriers for j in layer.joints])


def layer_points(world_rot: np.ndarray, world_pos: np.ndarray, skeleton: Skeleton, layer: Layer) -> np.ndarray:
    """A layer's point cloud (F, L, 3): its body joints in the frame of the joint it hangs from.

    A child layer is compared in its attachment's frame so that what the rest of the body does
    does not count; a layer rooted at the skeleton root keeps world space (the distance's
    alignment removes facing and position).
    """
    joints = np.asarray(layer.joints)[cloud_mask(skeleton, layer)]
    attach = int(skeleton.parents[skeleton.index(layer.root)])
    if attach < 0:
        return world_pos[:, joints]
    rel = world_pos[:, joints] - world_pos[:, attach, None]
    return np.einsum("fba,fjb->fja", world_rot[:, attach], rel)


def check_same_skeleton(clips: Sequence[Clip]) -> None:
    """Raise a BVHError naming the first clip and joint whose skeleton differs from the first."""
    if not clips:
        return
    first = clips[0]
    for clip in clips[1:]:
        diff = first.skeleton.difference(clip.skeleton)
        if diff is not None:
            raise BVHError(
                f"skeleton differs from the one in {first.source or first.name}: {diff}",
                path=clip.source or clip.name,
            )
