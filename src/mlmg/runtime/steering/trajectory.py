"""Where each clip frame leads: the root's ground position, facing and speed per frame, and its
position and facing a few moments ahead in the character's own frame, for every clip, as flat
arrays end to end (the frame order of ``GraphTables.clip_start``). Made once per graph, when a
steered character first needs it (``SteerGraph.of``), and shared by every character playing it.

The root is the pelvis' ground point (x, z), the track the alignment moves (Y up). Its facing is
the pelvis' yaw (``quat.yaw``: 0 faces +Z) smoothed over a second, as the splice's heading, plus
one offset for the whole skeleton that turns it into the direction of travel (a rig whose pelvis
faces +X walks along its yaw + 90 degrees). Past a clip's last frame a future sample goes on at
the clip's velocity over its last third of a second, facing held: the graph plays on into
another clip there, and a walk's next clip walks on.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import uniform_filter1d
from scipy.spatial.transform import Rotation

from mlmg.graph.multilayer import MultiLayerGraph
from mlmg.motion import quat
from mlmg.motion.skeleton import world_transforms

FUTURE_SECONDS = (1.0 / 3.0, 2.0 / 3.0, 1.0)  # the moments ahead each frame knows
FACING_SMOOTHING_SECONDS = 1.0
SPEED_SMOOTHING_SECONDS = 0.5
END_VELOCITY_SECONDS = 1.0 / 3.0  # past a clip's end, the root goes on at its velocity over this


def rotate(theta: np.ndarray | float, x: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(x, z) turned about +Y by ``theta`` (the alignment's convention: +Z goes to (sin, cos))."""
    c, s = np.cos(theta), np.sin(theta)
    return c * x + s * z, -s * x + c * z


def wrap(angle: np.ndarray | float) -> np.ndarray:
    """Angles into [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


class RootTrajectory:
    """Per frame of every clip (rows end to end, clip ``c`` from ``clip_start[c]``): ``pos`` (N, 2)
    the root's ground point and ``facing`` (N,) in the clip's own coordinates, ``speed`` (N,)
    units per second, and ``future`` (N, K, 2) / ``future_facing`` (N, K): where the root is and
    how it faces ``FUTURE_SECONDS[k]`` later, relative to the frame's own position and facing."""

    def __init__(self, graph: MultiLayerGraph):
        sk, fps = graph.skeleton, float(graph.fps)
        self.fps = fps
        lengths = np.array([c.n_frames for c in graph.clips], dtype=np.int64)
        self.clip_start = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
        starts = self.clip_start.tolist()
        self._bounds = list(zip(starts[:-1], starts[1:], strict=True))
        chain = list(sk.pelvis_chain)
        pos, yaw, height = [], [], []
        for clip in graph.clips:  # a few joints' world transforms per clip, vectorized over frames
            rot, p = world_transforms(sk, clip.rotations, clip.translations, chain)
            pos.append(p[:, -1][:, [0, 2]])
            height.append(p[:, -1, 1])
            raw = np.unwrap(quat.yaw(Rotation.from_matrix(rot[:, -1]).as_quat()))
            yaw.append(uniform_filter1d(raw, size=max(1, round(FACING_SMOOTHING_SECONDS * fps)), mode="nearest"))
        self.pos = np.ascontiguousarray(np.concatenate(pos))
        self.pelvis_height = float(np.median(np.concatenate(height)))  # the figure's scale
        self.clip_of = np.repeat(np.arange(lengths.size), lengths)
        self.frame_of = np.arange(self.pos.shape[0]) - self.clip_start[self.clip_of]
        velocity = self._velocity(lengths)
        speed = np.linalg.norm(velocity, axis=1)
        self.speed = np.concatenate([
            uniform_filter1d(speed[a:b], size=max(1, round(SPEED_SMOOTHING_SECONDS * fps)), mode="nearest")
            for a, b in zip(self.clip_start[:-1], self.clip_start[1:], strict=True)
        ])  # fmt: skip
        yaw_all = np.concatenate(yaw)
        self.facing_offset = _travel_offset(yaw_all, velocity, self.speed)
        self.facing = yaw_all + self.facing_offset
        self.clip_speed = np.array([float(np.mean(self.speed[a:b])) for a, b in
                                    zip(self.clip_start[:-1], self.clip_start[1:], strict=True)])  # fmt: skip
        self.future, self.future_facing = self._futures(lengths)

    def row(self, clip: int | np.ndarray, frame: int | np.ndarray) -> np.ndarray:
        """The rows of (clip, frame), the frame clamped into the clip."""
        clip = np.asarray(clip, dtype=np.int64)
        last = self.clip_start[clip + 1] - self.clip_start[clip] - 1
        return self.clip_start[clip] + np.clip(np.asarray(frame, dtype=np.int64), 0, last)

    def row_at(self, clip: int, frame: int) -> int:
        """``row`` of one (clip, frame), in plain Python (the per-step callers' hot path)."""
        start, stop = self._bounds[clip]
        return min(max(start + frame, start), stop - 1)

    def _velocity(self, lengths: np.ndarray) -> np.ndarray:
        """(N, 2) ground velocity, units per second (central differences inside each clip)."""
        v = np.zeros_like(self.pos)
        for a, b in zip(self.clip_start[:-1], self.clip_start[1:], strict=True):
            if b - a > 1:
                v[a:b] = np.gradient(self.pos[a:b], axis=0) * self.fps
        return v

    def _futures(self, lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``future`` and ``future_facing`` (see the class docstring), past an end extrapolated."""
        n = self.pos.shape[0]
        ahead = np.round(np.asarray(FUTURE_SECONDS) * self.fps).astype(np.int64)
        frame = self.frame_of[:, None] + ahead[None, :]
        last = lengths[self.clip_of][:, None] - 1
        beyond = np.maximum(frame - last, 0) / self.fps  # seconds past the clip's last frame
        at = self.clip_start[self.clip_of][:, None] + np.minimum(frame, last)
        end = self.clip_start[1:] - 1
        back = np.maximum(end - round(END_VELOCITY_SECONDS * self.fps), self.clip_start[:-1])
        span = np.maximum(end - back, 1) / self.fps
        end_velocity = ((self.pos[end] - self.pos[back]) / span[:, None])[self.clip_of]  # (N, 2)
        target = self.pos[at] + beyond[..., None] * end_velocity[:, None, :]
        dx, dz = target[..., 0] - self.pos[:, None, 0], target[..., 1] - self.pos[:, None, 1]
        fx, fz = rotate(-self.facing[:, None], dx, dz)
        future = np.stack([fx, fz], axis=-1).reshape(n, ahead.size, 2)
        return np.ascontiguousarray(future), self.facing[at] - self.facing[:, None]


def _travel_offset(yaw: np.ndarray, velocity: np.ndarray, speed: np.ndarray) -> float:
    """The one angle from the pelvis' yaw to the direction of travel, over the frames that move
    (faster than half the fastest clip frame's median speed), as a circular mean; 0 if none do."""
    moving = speed > 0.5 * np.median(speed[speed >= np.percentile(speed, 90)]) if speed.size else speed
    if not np.any(moving):
        return 0.0
    travel = np.arctan2(velocity[moving, 0], velocity[moving, 1])
    d = wrap(travel - yaw[moving])
    return float(np.arctan2(np.sin(d).mean(), np.cos(d).mean()))
