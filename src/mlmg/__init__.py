"""mlmg: multi-layered motion graphs built from BVH clips, driven by Motion Script.

The names below are the public API; each lives in the stage that owns it (``mlmg.motion``,
``mlmg.project``, ``mlmg.construct``, ``mlmg.graph``, ``mlmg.runtime``, ``mlmg.script``,
``mlmg.apps``). Those past the motion data load on first use, so ``import mlmg`` stays quick.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from mlmg._version import __version__
from mlmg.errors import MlmgError
from mlmg.motion.bvh import load_bvh, load_bvhs, save_bvh
from mlmg.motion.clip import Clip
from mlmg.motion.gltf import save_gltf
from mlmg.motion.skeleton import Layer, Skeleton

if TYPE_CHECKING:
    from mlmg.construct.layers import build_multilayer
    from mlmg.graph.multilayer import MultiLayerGraph
    from mlmg.graph.store import load_graph, save_graph
    from mlmg.project.load import Project, load_project
    from mlmg.runtime.controller import Controller, Settings
    from mlmg.runtime.crowd import Crowd
    from mlmg.script.parser import parse_command, parse_script

_LAZY = {
    "build_multilayer": "mlmg.construct.layers",
    "MultiLayerGraph": "mlmg.graph.multilayer",
    "load_graph": "mlmg.graph.store",
    "save_graph": "mlmg.graph.store",
    "Project": "mlmg.project.load",
    "load_project": "mlmg.project.load",
    "Controller": "mlmg.runtime.controller",
    "Settings": "mlmg.runtime.controller",
    "Crowd": "mlmg.runtime.crowd",
    "parse_command": "mlmg.script.parser",
    "parse_script": "mlmg.script.parser",
}

__all__ = [
    "Clip",
    "Controller",
    "Crowd",
    "Layer",
    "MlmgError",
    "MultiLayerGraph",
    "Project",
    "Settings",
    "Skeleton",
    "__version__",
    "build_multilayer",
    "load_bvh",
    "load_bvhs",
    "load_graph",
    "load_project",
    "parse_command",
    "parse_script",
    "save_bvh",
    "save_gltf",
    "save_graph",
]


def __getattr__(name: str) -> object:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'mlmg' has no attribute {name!r}")
