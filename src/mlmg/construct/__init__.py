"""Building a multi-layered graph from a project: distances, transitions, pruning, OMS, motion level."""

from mlmg.construct.layers import build_multilayer

__all__ = ["build_multilayer"]
