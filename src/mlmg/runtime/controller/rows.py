"""Making, viewing and moving the characters' rows (``kernels.Rows``): every character's state as
flat arrays, one row per character. The kernels step them in place, and the Python code reads
and writes them through typed views (``track.Track`` for a layer's columns, ``State`` for the
rest); there is no other copy of a character's state."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from mlmg.runtime.controller.kernels import N_FIELDS, Rows, Scratch

if TYPE_CHECKING:
    from mlmg.runtime.controller.tables import GraphTables


def allocate(tables: GraphTables, capacity: int, keep: Rows | None = None, n: int = 0) -> Rows:
    """Zeroed rows for ``capacity`` characters, the first ``n`` copied from ``keep``."""
    made = Rows(*(layout.of(tables, capacity) for layout in Rows._field_defaults.values()))
    if keep is not None:
        for fresh, old in zip(made, keep, strict=True):
            fresh[:n] = old[:n]
    return made


def view(rows: Rows, row: int) -> Rows:
    """One character's row of every array, as views (1, ...)."""
    return Rows(*(array[row : row + 1] for array in rows))


def copy_row(src: Rows, i: int, dst: Rows, j: int) -> None:
    """Row ``i`` of ``src`` into row ``j`` of ``dst``."""
    for a, b in zip(src, dst, strict=True):
        b[j] = a[i]


def scratch(tables: GraphTables) -> Scratch:
    """The kernels' working space for rows on ``tables``' graph."""
    depth = max(1, tables.feet.chains.shape[1])
    return Scratch(
        np.zeros((tables.n_layers, N_FIELDS)), np.zeros((tables.n_joints, 4)), np.zeros((tables.n_joints, 3)),
        np.zeros((2, tables.n_legs), dtype=np.bool_), np.zeros((depth, 4)), np.zeros((depth, 3)),
    )  # fmt: skip
