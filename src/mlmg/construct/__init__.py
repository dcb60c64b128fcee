"""Building a multi-layered graph from a project (``layers.build_multilayer``): the tiled distance
scan (``distance``, its tiles run by ``executors`` as ``plan`` asks), each layer's threshold
(``threshold``), bridges and the connectivity record (``coverage``), transitions
(``candidates``), pruning to the largest SCC (``prune``), the motion-level paths
(``clip_paths``); OMS comes from the scan."""

from mlmg.construct.layers import build_multilayer

__all__ = ["build_multilayer"]
