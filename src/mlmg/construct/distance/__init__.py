"""Kovar's windowed point-cloud distance: the direct reference, the per-window features, the fused
numba kernel and the tiled scan that the graph build runs."""

from mlmg.construct.distance.kernel import find_local_minima
from mlmg.construct.distance.reference import distance_block, reference_window_distance
from mlmg.construct.distance.scan import ScanResult, scan
from mlmg.motion.alignment import apply_alignment, inverse_alignment

__all__ = [
    "ScanResult",
    "apply_alignment",
    "distance_block",
    "find_local_minima",
    "inverse_alignment",
    "reference_window_distance",
    "scan",
]
