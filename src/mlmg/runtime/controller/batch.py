"""Rows of characters stepped by one kernel call: the numeric side of their tracks, their blend
frames, foot-lock state and pose buffers, all preallocated, for one graph and one ``Settings``.

A character's Python ``State`` stays the authority for everything the Python code decides. The
kernel advances a row only through quiet steps and marks it *stale*; the Python side reads the
row back (:meth:`Batch.pull`) before anyone looks at or changes it, and writes it out
(:meth:`Batch.push`) after a step it made or a change from outside (*dirty* rows). A stand-alone
controller is a batch of one row; a ``Crowd`` shares one batch among many.
"""

from __future__ import annotations

import numpy as np

from mlmg.graph.multilayer import MultiLayerGraph
from mlmg.runtime.controller import kernels, planning, playback
from mlmg.runtime.controller.blend_cache import BLEND_CACHE_SIZE, TransitionFrames
from mlmg.runtime.controller.blend_length import MAX_WINDOWS
from mlmg.runtime.controller.compose import pose as reference_pose
from mlmg.runtime.controller.features import GraphFeatures
from mlmg.runtime.controller.settings import Settings
from mlmg.runtime.controller.state import State
from mlmg.runtime.controller.track import Blend, Mode
from mlmg.runtime.footlock import STATE_FIELDS

MODE_CODE = {mode: code for code, mode in enumerate(Mode)}  # kernels.FOLLOW ... kernels.FADE
ROW_ARRAYS = ("tf", "steps", "played", "stale", "slot_rot", "slot_trans", "out_rot", "out_trans", "foot_state")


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
        lock = t.feet
        self.flags = np.zeros(6, dtype=np.int64)
        self.flags[kernels.F_ROOT], self.flags[kernels.F_WINDOW] = t.root, t.window
        self.flags[kernels.F_SPLICE_TIMING] = settings.splice_timing
        self.flags[kernels.F_SPLICE_POSTURE] = settings.splice_posture
        self.flags[kernels.F_INERTIALIZE] = settings.blending == "inertialize"
        self.flags[kernels.F_FOOT_LOCK] = settings.foot_lock
        self.params = np.zeros(4)
        self.params[kernels.P_FPS], self.params[kernels.P_LOOKAHEAD] = t.fps, planning.LOOP_LOOKAHEAD
        self.params[kernels.P_MIN_RATE], self.params[kernels.P_MAX_RATE] = settings.min_rate, settings.max_rate
        depth = max(1, lock.chains.shape[1])
        self.work = np.zeros((t.n_layers, kernels.N_FIELDS))
        self.tmp_r, self.tmp_t = np.zeros((t.n_joints, 4)), np.zeros((t.n_joints, 3))
        self.contact = np.zeros((2, t.n_legs), dtype=np.bool_)  # the shown side's, the other side's
        self.wq, self.wp = np.zeros((depth, 4)), np.zeros((depth, 3))
        self.one = np.zeros(1, dtype=np.int64)
        self.states: list[State] = []
        self.slots: list[Slot] = []
        self.shown_blends: list[list[Blend | None]] = []  # the blend whose frames each row's slot holds
        self.dirty: set[int] = set()
        self._allocate(max(1, capacity))

    def _allocate(self, capacity: int) -> None:
        """(Re)make the per-row arrays with room for ``capacity`` rows, keeping the rows in use."""
        t, n = self.tables, len(self.states)
        longest = MAX_WINDOWS * t.window  # a blend's frames (blend_length)
        shapes = {
            "tf": ((capacity, t.n_layers, kernels.N_FIELDS), np.float64),
            "steps": ((capacity,), np.int64),
            "played": ((capacity, t.n_clips), np.int64),
            "stale": ((capacity,), np.uint8),
            "slow": ((capacity,), np.int64),
            "slot_rot": ((capacity, longest, t.slot_width, 4), np.float64),
            "slot_trans": ((capacity, longest, t.slot_width, 3), np.float64),
            "out_rot": ((capacity, t.n_joints, 4), np.float64),
            "out_trans": ((capacity, t.n_joints, 3), np.float64),
            "foot_state": ((capacity, t.n_legs, STATE_FIELDS), np.float64),
        }
        for name, (shape, dtype) in shapes.items():
            fresh = np.zeros(shape, dtype=dtype)
            if n:
                fresh[:n] = getattr(self, name)[:n]
            setattr(self, name, fresh)
        self.all_rows = np.arange(capacity, dtype=np.int64)
        self.capacity = capacity
        self.buffers = (
            self.slot_rot, self.slot_trans, self.out_rot, self.out_trans, self.foot_state,
            self.tmp_r, self.tmp_t, self.contact, self.wq, self.wp,
        )  # fmt: skip

    def __len__(self) -> int:
        return len(self.states)

    # --- rows ---------------------------------------------------------------------------------

    def add(self, state: State) -> Slot:
        """A row for ``state`` (its pose buffer holds the start pose, feet not yet locked)."""
        if state.graph is not self.graph or state.transition_frames is not self.frames:
            raise ValueError("a batch's characters share its graph and its transition frames")
        row = len(self.states)
        if row == self.capacity:
            self._allocate(2 * self.capacity)
        self.states.append(state)
        self.slots.append(Slot(row))
        self.shown_blends.append([None] * self.tables.n_layers)
        self.foot_state[row] = 0.0
        self.played[row] = 0
        self.out_rot[row], self.out_trans[row] = reference_pose(state)
        self.push(row)
        return self.slots[row]

    def remove(self, slot: Slot) -> None:
        """Drop a row; the last row moves into its place, so rows stay 0..n-1."""
        row, last = slot.row, len(self.states) - 1
        self.sync(row)
        self.dirty.discard(row)
        if row != last:
            self.sync(last)
            for name in ROW_ARRAYS:
                array = getattr(self, name)
                array[row] = array[last]
            self.states[row], self.slots[row], self.shown_blends[row] = (
                self.states[last],
                self.slots[last],
                self.shown_blends[last],
            )
            self.slots[row].row = row
            if last in self.dirty:
                self.dirty.discard(last)
                self.dirty.add(row)
        self.states.pop()
        self.slots.pop()
        self.shown_blends.pop()
        slot.row = -1

    # --- the two sides of a row ---------------------------------------------------------------

    def push(self, row: int) -> None:
        """Write a row's Python tracks into its arrays (and a new blend's frames into its slot)."""
        state = self.states[row]
        shown = self.shown_blends[row]
        values = []
        clips = []  # every clip the kernels may read for this row: played, or blended from or into
        for li, track in enumerate(state.tracks):
            blend = track.blend
            if track.clip >= 0:  # -1: a layer that has only ever followed
                clips.append(track.clip)
            if blend is not None:
                edges = self.graph.layers[li].graph.transitions
                clips += [int(edges.src_clip[blend.edge]), int(edges.dst_clip[blend.edge])]
            if blend is not None and blend is not shown[li]:
                joints = self.tables.slot_joints[li]
                at = slice(int(self.tables.slot_offset[li]), int(self.tables.slot_offset[li]) + joints.size)
                self.slot_rot[row, : blend.frames, at] = blend.rotations[:, joints]
                self.slot_trans[row, : blend.frames, at] = blend.translations[:, joints]
            shown[li] = blend
            theta, x0, z0 = track.align
            values.append(
                (
                    MODE_CODE[track.mode], track.clip, track.frame, track.rate, theta, x0, z0,
                    -1 if blend is None else blend.edge, 0 if blend is None else blend.t, track.fade_t,
                    track.home, track.arrived, len(track.plan), track.plan[0] if track.plan else -1,
                    track.pending is not None, 0 if blend is None else blend.offset, state.head_shift(track),
                    track.fade_frames, 0 if blend is None else blend.frames,
                )
            )  # fmt: skip
        self.tables.fill(clips)
        self.tf[row] = values
        self.steps[row] = state.n_steps
        self.stale[row] = 0

    def pull(self, row: int) -> None:
        """Bring a stale row's Python tracks up to what the kernel stepped them to."""
        state = self.states[row]
        for track, v in zip(state.tracks, self.tf[row].tolist(), strict=True):
            if track.mode is Mode.FOLLOW:
                continue  # the kernel never moves a following track
            track.clip, track.frame, track.rate = int(v[kernels.CLIP]), v[kernels.FRAME], v[kernels.RATE]
            track.align = (v[kernels.THETA], v[kernels.X0], v[kernels.Z0])
            track.fade_t = int(v[kernels.FADE_T])
            if track.blend is not None:
                if v[kernels.EDGE] < 0:
                    track.blend = None
                else:
                    track.blend.t = int(v[kernels.BT])
        state.n_steps = int(self.steps[row])
        self.stale[row] = 0

    def sync(self, row: int) -> None:
        """Make a row's Python tracks current (before reading them)."""
        if self.stale[row]:
            self.pull(row)

    def touch(self, row: int) -> None:
        """Make a row current and note that Python code may change it (pushed before the next step)."""
        self.sync(row)
        self.dirty.add(row)

    # --- stepping -----------------------------------------------------------------------------

    def step(self, rows: np.ndarray | None = None) -> None:
        """One frame of ``rows`` (default: all): quiet steps in the kernel, the others by the
        Python code of ``playback``; every row's pose lands in ``out_rot`` / ``out_trans``.

        A row whose Python step raises is left out (not composed) while the others finish; then
        :class:`StepFailures` names the rows and their errors."""
        if rows is None:
            rows = self.all_rows[: len(self.states)]
        for row in self.dirty:
            self.push(row)
        self.dirty.clear()
        n_slow = self._kernel(rows, rows.size, True)
        if not n_slow:
            return
        stepped, failures = 0, []
        for row in self.slow[:n_slow].tolist():
            try:
                self.sync(row)
                state = self.states[row]
                playback.step(state)
                self.played[row, state.tracks[state.root].clip] += 1
                self.push(row)
            except Exception as exc:  # one character's failure must not stop the others'
                failures.append((row, exc))
                continue
            self.slow[stepped] = row
            stepped += 1
        self._kernel(self.slow, stepped, False)  # compose the rows the Python code stepped
        if failures:
            raise StepFailures(failures)

    def _kernel(self, rows: np.ndarray, n: int, advance: bool) -> int:
        """kernels.step_rows on this batch's arrays."""
        return kernels.step_rows(
            rows, n, advance, self.tf, self.steps, self.played, self.stale, self.slow, self.work,
            self.tables.kernel, self.tables.foot, self.flags, self.params, self.buffers,
        )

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
