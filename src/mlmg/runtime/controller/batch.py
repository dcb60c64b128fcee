"""Characters stepped by one kernel call, for one graph and one ``Settings``: their rows
(``rows.Rows``: tracks, blend frames, foot-lock state, pose buffers), preallocated.

A row is the character's state itself: the kernel steps the quiet rows in place, and the Python
code of ``playback`` steps the others through the views of the character's ``State`` (its
tracks), so neither side copies anything to the other. A stand-alone controller is a batch of
one row; a ``Crowd`` shares one batch among many.
"""

from __future__ import annotations

import numpy as np

from mlmg.graph.multilayer import MultiLayerGraph
from mlmg.runtime.controller import kernels, planning, playback, rows
from mlmg.runtime.controller.blend_cache import BLEND_CACHE_SIZE, TransitionFrames
from mlmg.runtime.controller.compose import pose as reference_pose
from mlmg.runtime.controller.features import GraphFeatures
from mlmg.runtime.controller.settings import Settings
from mlmg.runtime.controller.state import State


class Slot:
    """Where a character's row is; a batch moves rows when one leaves, and updates this."""

    __slots__ = ("row",)

    def __init__(self, row: int):
        self.row = row


class Batch:
    """Preallocated rows for characters on ``graph`` with ``settings``; grows as they are added."""

    def __init__(
        self,
        graph: MultiLayerGraph,
        settings: Settings,
        capacity: int = 1,
        cache_size: int = BLEND_CACHE_SIZE,
    ):
        self.graph = graph
        self.settings = settings
        self.tables = t = GraphFeatures.of(graph).tables(graph)
        self.frames = TransitionFrames(graph, settings.blending, settings.inertia_halflife, cache_size)
        self.flags = np.zeros(6, dtype=np.int64)
        self.flags[kernels.F_ROOT], self.flags[kernels.F_WINDOW] = t.root, t.window
        self.flags[kernels.F_SPLICE_TIMING] = settings.splice_timing
        self.flags[kernels.F_SPLICE_POSTURE] = settings.splice_posture
        self.flags[kernels.F_INERTIALIZE] = settings.blending == "inertialize"
        self.flags[kernels.F_FOOT_LOCK] = settings.foot_lock
        self.params = np.zeros(4)
        self.params[kernels.P_FPS], self.params[kernels.P_LOOKAHEAD] = t.fps, planning.LOOP_LOOKAHEAD
        self.params[kernels.P_MIN_RATE], self.params[kernels.P_MAX_RATE] = settings.min_rate, settings.max_rate
        self.scratch = rows.scratch(t)
        self.one = np.zeros(1, dtype=np.int64)
        self.states: list[State] = []
        self.slots: list[Slot] = []
        self.rows = rows.allocate(t, max(1, capacity))
        self._index(max(1, capacity))

    def _index(self, capacity: int) -> None:
        """The row-index arrays for ``capacity`` rows, and the kernel's arguments as it takes them
        (plain tuples: kernels.step_rows)."""
        t = self.tables
        self._args = tuple(self.rows), tuple(t.kernel), tuple(t.foot), tuple(self.scratch)
        self.slow = np.zeros(capacity, dtype=np.int64)
        self.all_rows = np.arange(capacity, dtype=np.int64)
        self.capacity = capacity

    def _grow(self, capacity: int) -> None:
        """Room for ``capacity`` rows, the rows in use copied over (and their characters rebound)."""
        self.rows = rows.allocate(self.tables, capacity, self.rows, len(self.states))
        for row, state in enumerate(self.states):
            state.bind(rows.view(self.rows, row))
        self._index(capacity)

    def __len__(self) -> int:
        return len(self.states)

    # --- rows ---------------------------------------------------------------------------------

    def add(self, state: State) -> Slot:
        """A row for ``state``, its values moved in (its pose buffer holds the start pose, feet not yet locked)."""
        if state.graph is not self.graph or state.transition_frames is not self.frames:
            raise ValueError("a batch's characters share its graph and its transition frames")
        row = len(self.states)
        if row == self.capacity:
            self._grow(2 * self.capacity)
        rows.copy_row(state.row, 0, self.rows, row)
        state.bind(rows.view(self.rows, row))
        self.states.append(state)
        self.slots.append(Slot(row))
        self.rows.out_rot[row], self.rows.out_trans[row] = reference_pose(state)
        return self.slots[row]

    def remove(self, slot: Slot) -> None:
        """Drop a row (its character keeps a copy of it); the last row moves into its place, so
        rows stay 0..n-1."""
        row, last = slot.row, len(self.states) - 1
        leaving = rows.allocate(self.tables, 1)
        rows.copy_row(self.rows, row, leaving, 0)
        self.states[row].bind(leaving)
        if row != last:
            rows.copy_row(self.rows, last, self.rows, row)
            self.states[row], self.slots[row] = self.states[last], self.slots[last]
            self.states[row].bind(rows.view(self.rows, row))
            self.slots[row].row = row
        self.states.pop()
        self.slots.pop()
        slot.row = -1

    # --- stepping -----------------------------------------------------------------------------

    def step(self, which: np.ndarray | None = None) -> None:
        """One frame of rows ``which`` (default: all): quiet steps in the kernel, the others by the
        Python code of ``playback``; every row's pose lands in ``rows.out_rot`` / ``out_trans``.

        A row whose Python step raises is left out (not composed) while the others finish; then
        :class:`StepFailures` names the rows and their errors."""
        if which is None:
            which = self.all_rows[: len(self.states)]
        n_slow = self._kernel(which, which.size, True)
        if not n_slow:
            return
        stepped, failures = 0, []
        for row in self.slow[:n_slow].tolist():
            try:
                state = self.states[row]
                playback.step(state)
                self.rows.played[row, state.tracks[state.root].clip] += 1
            except Exception as exc:  # one character's failure must not stop the others'
                failures.append((row, exc))
                continue
            self.slow[stepped] = row
            stepped += 1
        self._kernel(self.slow, stepped, False)  # compose the rows the Python code stepped
        if failures:
            raise StepFailures(failures)

    def _kernel(self, which: np.ndarray, n: int, advance: bool) -> int:
        """kernels.step_rows on this batch's rows."""
        r, g, feet, scratch = self._args
        return kernels.step_rows(which, n, advance, r, self.slow, g, feet, self.flags, self.params, scratch)

    def step_one(self, row: int) -> None:
        """One frame of one row; its error, if its step fails, is raised as it is."""
        self.one[0] = row
        try:
            self.step(self.one)
        except StepFailures as failed:
            raise failed.failures[0][1] from None


class StepFailures(Exception):
    """Rows whose step raised, with the errors (row, exception); the other rows were stepped."""

    def __init__(self, failures: list[tuple[int, Exception]]):
        super().__init__("; ".join(f"row {row}: {type(exc).__name__}: {exc}" for row, exc in failures))
        self.failures = failures
