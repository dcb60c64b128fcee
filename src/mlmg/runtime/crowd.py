"""Many characters on one graph, stepped together: one kernel call advances and composes every
character whose frame only plays on, and the Python code makes the few steps that decide
something. Each character is a full ``Controller`` (its own layers, requests, seed and event
log); they share the graph, its features and tables, and the cache of transition frames."""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np

from mlmg.graph.multilayer import MultiLayerGraph
from mlmg.runtime.controller import Controller, Settings
from mlmg.runtime.controller.batch import Batch, StepFailures

CROWD_CACHE_SIZE = 4096  # transitions whose blended frames the characters share (about 12 KB each)


class Crowd:
    """Characters playing ``graph`` with one ``Settings``. ``step()`` moves them all a frame and
    returns their poses, (n, J, 4) and (n, J, 3), in the order of ``members``: the crowd's own
    buffers, overwritten by the next step (copy what you keep)."""

    def __init__(
        self,
        graph: MultiLayerGraph,
        settings: Settings | None = None,
        *,
        capacity: int = 16,
        cache_size: int = CROWD_CACHE_SIZE,
    ):
        self.graph = graph
        self.settings = settings or Settings()
        self._batch = Batch(graph, self.settings, capacity, cache_size)
        self.members: list[Controller] = []  # members[i] plays row i of the buffers

    def add(
        self,
        start: str | int | None = None,
        *,
        frame: int | None = None,
        seed: int = 0,
        event_limit: int | None = None,
    ) -> Controller:
        """A new character, as ``Controller(graph, start, frame=..., seed=...)`` would start."""
        controller = Controller(
            self.graph, start, frame=frame, seed=seed, settings=self.settings, event_limit=event_limit,
            batch=self._batch,
        )
        self.members.append(controller)
        return controller

    def remove(self, controller: Controller) -> None:
        """Take a character out; the last member takes its place in ``members`` and the buffers."""
        index = self.members.index(controller)
        self._batch.remove(controller._slot)
        last = self.members.pop()
        if last is not controller:
            self.members[index] = last

    def step(self, members: Sequence[Controller] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """One frame of every member (or of ``members`` only: the others keep their pose).

        If some members' steps raise, the others are stepped all the same and then
        :class:`CrowdStepError` names the failed members (remove them; ``poses`` has the frame)."""
        rows = None if members is None else np.array([m._slot.row for m in members], dtype=np.int64)
        for member in self.members if members is None else members:
            member._steer()  # a goal per character (runtime/steering)
        try:
            self._batch.step(rows)
        except StepFailures as failed:
            raise CrowdStepError([(self.members[row], exc) for row, exc in failed.failures]) from None
        return self.poses

    @property
    def poses(self) -> tuple[np.ndarray, np.ndarray]:
        """Every member's last pose, (n, J, 4) and (n, J, 3): views of the crowd's buffers."""
        n = len(self.members)
        return self._batch.rows.out_rot[:n], self._batch.rows.out_trans[:n]

    def index(self, controller: Controller) -> int:
        """Where a member is in ``members`` and the pose buffers."""
        row = controller._slot.row
        if not 0 <= row < len(self.members) or self.members[row] is not controller:
            raise ValueError("not a member of this crowd")
        return row

    def __len__(self) -> int:
        return len(self.members)

    def __iter__(self) -> Iterator[Controller]:
        return iter(self.members)


class CrowdStepError(Exception):
    """Members whose step raised, with the errors; the rest of the crowd was stepped."""

    def __init__(self, failures: list[tuple[Controller, Exception]]):
        super().__init__("; ".join(f"{type(exc).__name__}: {exc}" for _, exc in failures))
        self.failures = failures
