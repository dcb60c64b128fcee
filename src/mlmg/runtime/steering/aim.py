"""The desired trajectory toward a goal: from any ground point, where the root should be ``tau``
seconds later and which way it should face, vectorized over many points (the landings of the
candidate transitions) and moments. A point is walked to in a straight line; a path is followed
by pure pursuit (the point ``speed * tau`` further along it than the point's projection); a
stick and a heading go straight on their direction."""

from __future__ import annotations

import numpy as np

from mlmg.runtime.steering.goal import Goal, HeadingGoal, PathGoal, PointGoal, Stick


class Path:
    """A polyline (n, 2) with its arc lengths, for projections and points along it."""

    def __init__(self, points: np.ndarray):
        self.points = np.asarray(points, dtype=np.float64)
        seg = np.diff(self.points, axis=0)
        self.length = np.linalg.norm(seg, axis=1)
        keep = self.length > 0
        self.start, self.seg, self.length = self.points[:-1][keep], seg[keep], self.length[keep]
        if self.length.size == 0:
            raise ValueError("a path needs two distinct points")
        self.s0 = np.concatenate([[0.0], np.cumsum(self.length)[:-1]])
        self.total = float(self.length.sum())
        self.end = self.points[-1]

    def project(
        self, x: np.ndarray, z: np.ndarray, least: float = 0.0, most: float = np.inf
    ) -> tuple[np.ndarray, np.ndarray]:
        """(arc length of the nearest point between ``least`` and ``most``, distance to the path)
        per point; only the segments in that stretch are looked at."""
        lo = max(int(np.searchsorted(self.s0, least, side="right")) - 1, 0)
        hi = max(int(np.searchsorted(self.s0, most, side="right")), lo + 1)
        start, seg, length = self.start[lo:hi], self.seg[lo:hi], self.length[lo:hi]
        px = np.stack([np.ravel(x), np.ravel(z)], axis=1)[:, None, :] - start[None]  # (n, S, 2)
        t = np.clip(np.einsum("nsd,sd->ns", px, seg) / length**2, 0.0, 1.0)
        s = self.s0[lo:hi][None] + t * length[None]
        gap = np.linalg.norm(px - t[..., None] * seg[None], axis=-1)
        gap = np.where(s >= least - 1e-9, gap, np.inf)
        best = np.argmin(gap, axis=1)
        rows = np.arange(best.size)
        return s[rows, best].reshape(np.shape(x)), gap[rows, best].reshape(np.shape(x))

    def distance(self, x: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Distance of each point to the whole path."""
        return self.project(x, z)[1]

    def at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The path's (x, z) at arc lengths ``s`` (clamped to its ends)."""
        s = np.clip(s, 0.0, self.total)
        i = np.clip(np.searchsorted(self.s0, s, side="right") - 1, 0, self.s0.size - 1)
        t = (s - self.s0[i]) / self.length[i]
        p = self.start[i] + t[..., None] * self.seg[i]
        return p[..., 0], p[..., 1]


def aim(
    goal: Goal,
    path: Path | None,
    progress: float,
    speed: float,
    x: np.ndarray,
    z: np.ndarray,
    tau: np.ndarray,
    reach: float = np.inf,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Desired (x, z, facing), each (n, K), ``tau`` (n, K) or (K,) seconds after being at the
    points (x, z) (n,), moving at ``speed``; a path's projections are taken between ``progress``
    (the arc length reached so far, so a path that crosses itself is followed on) and ``reach``
    further along it."""
    x, z = np.asarray(x, dtype=np.float64)[:, None], np.asarray(z, dtype=np.float64)[:, None]
    tau = np.broadcast_to(np.asarray(tau, dtype=np.float64), np.broadcast_shapes(x.shape, np.shape(tau)))
    if isinstance(goal, PointGoal):
        tx, tz = goal.target
        dx, dz = tx - x, tz - z
        dist = np.hypot(dx, dz)
        ux, uz = dx / np.maximum(dist, 1e-9), dz / np.maximum(dist, 1e-9)
        reach = np.minimum(speed * tau, dist)
        facing = np.broadcast_to(np.arctan2(ux, uz), tau.shape)
        return x + ux * reach, z + uz * reach, facing
    if isinstance(goal, PathGoal):
        if path is None:
            raise ValueError("a path goal is aimed along its Path")
        s, _ = path.project(x[:, 0], z[:, 0], progress, progress + reach)
        ax, az = path.at(s[:, None] + speed * tau)
        ahead = path.at(s[:, None] + speed * tau + max(speed, 1e-9) * 0.5)
        facing = np.arctan2(ahead[0] - x, ahead[1] - z)
        return ax, az, facing
    if isinstance(goal, Stick):
        dx, dz = goal.direction
        facing = np.broadcast_to(np.arctan2(dx, dz), tau.shape)
        return x + dx * goal.speed * tau, z + dz * goal.speed * tau, facing
    if isinstance(goal, HeadingGoal):
        h = goal.heading
        facing = np.full(tau.shape, h)
        return x + np.sin(h) * speed * tau, z + np.cos(h) * speed * tau, facing
    raise TypeError(f"not a goal: {goal!r}")
