"""The reference path: every frame decided by the Python code of ``playback`` and composed by
numpy (``compose.pose``), the feet locked by ``FootLock`` and a rig's helpers put on their joints,
as the controller ran before the flat kernel. The fast path is tested frame for frame against it
and benchmarked beside it."""

from __future__ import annotations

from typing import Any

import numpy as np

from mlmg.graph.multilayer import MultiLayerGraph
from mlmg.runtime.controller import compose, playback
from mlmg.runtime.controller.controller import Controller
from mlmg.runtime.footlock import FootLock
from mlmg.runtime.pose_jit import follow_helpers, follow_rows


class ReferenceController(Controller):
    """A Controller that never uses the kernel (same arguments, same behaviour, slower)."""

    def __init__(self, graph: MultiLayerGraph, *args: Any, **kwargs: Any):
        super().__init__(graph, *args, **kwargs)
        feet = graph.feet
        self.foot_lock = FootLock(graph.skeleton, feet.knee_range, self.fps) if self.settings.foot_lock else None
        self._shown: tuple[np.ndarray, np.ndarray] | None = None  # the last pose step() returned
        self._played = np.zeros(len(graph.clips), dtype=np.int64)
        self._follow = follow_rows(graph.skeleton, graph.helper_targets)

    @property
    def frames_played(self) -> np.ndarray:
        return self._played

    def step(self) -> tuple[np.ndarray, np.ndarray]:
        self._steer()
        state = self._state
        playback.step(state)
        self._played[state.tracks[state.root].clip] += 1
        rot, trans = compose.pose(state)
        if self.foot_lock is not None:
            shown, other = compose.foot_contacts(state)
            self.foot_lock.apply(rot, trans, shown, state.tracks[state.root].blend is not None, other)
        follow_helpers(rot, trans, self._follow)
        self._shown = (rot, trans)
        return rot, trans

    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        if self._shown is None:
            return compose.pose(self._state)
        return self._shown[0].copy(), self._shown[1].copy()
