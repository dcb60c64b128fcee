"""Kovar's windowed point-cloud distance: the direct reference (``reference``), the per-window
features (``features``), the fused numba kernel (``kernel``), and the tiled scan the graph build
runs (``scan``: blocks and tiles, ``tile`` tasks, the transition ``budget``, the tile ``cache``),
which returns its candidates as ``WindowPairs`` (``pairs``)."""

from mlmg.construct.distance.kernel import find_local_minima
from mlmg.construct.distance.pairs import WindowPairs
from mlmg.construct.distance.reference import distance_block, reference_window_distance
from mlmg.construct.distance.scan import ScanResult, scan
from mlmg.motion.alignment import apply_alignment, inverse_alignment

__all__ = [
    "ScanResult",
    "WindowPairs",
    "apply_alignment",
    "distance_block",
    "find_local_minima",
    "inverse_alignment",
    "reference_window_distance",
    "scan",
]
