"""Plots (PNG, no display): of a built graph, distance heatmaps, OMS tables, motion-level graphs
and coverage against threshold (``plots``); of a BVH file, its feet (``feet``); ``mlmg plot``
(``plot_app``).

The names load :mod:`mlmg.apps.viz.plots` (and matplotlib) on first use, so that mounting the
`mlmg plot` commands does not slow down every other command.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from mlmg.apps.viz.plots import (
        PlotError,
        distance_matrix,
        plot_connectivity,
        plot_distance,
        plot_motion_graph,
        plot_oms,
    )

__all__ = ["PlotError", "distance_matrix", "plot_connectivity", "plot_distance", "plot_motion_graph", "plot_oms"]


def __getattr__(name: str) -> object:
    if name in __all__:
        return getattr(importlib.import_module("mlmg.apps.viz.plots"), name)
    raise AttributeError(f"module 'mlmg.apps.viz' has no attribute {name!r}")
