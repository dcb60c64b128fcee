"""Build every layer's graph from one loaded project: forward kinematics once, then per layer the
tiled distance pass (candidates and OMS block minima together), transitions, SCC pruning and
the motion-level shortest paths."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from mlmg.construct.distance import scan
from mlmg.construct.distance.cache import TileCache
from mlmg.construct.motion_level import motion_level
from mlmg.construct.plan import scan_options
from mlmg.construct.prune import build_graph
from mlmg.construct.transitions import make_transitions, pick_threshold
from mlmg.errors import BuildError
from mlmg.graph.multilayer import LayerGraph, MultiLayerGraph
from mlmg.motion.clip import cloud_mask, layer_points
from mlmg.project import Project

Progress = Callable[[str, int, int], None]


def _layer_clouds(project: Project) -> list[list[np.ndarray]]:
    """Every layer's point cloud of every clip (per layer, per clip), forward kinematics once
    per clip: a clip's world transforms are dropped as soon as its clouds are taken (on a large
    library they are several times the size of the clouds)."""
    clouds: list[list[np.ndarray]] = [[] for _ in project.layers]
    for clip in project.clips:
        world = clip.global_transforms()
        for li, layer in enumerate(project.layers):
            clouds[li].append(layer_points(*world, project.skeleton, layer))
    return clouds


def build_multilayer(
    project: Project, progress: Progress | None = None, *, executor=None, cache: TileCache | None = None
) -> MultiLayerGraph:
    """The multi-layered graph of a project; ``progress(layer, done, total)`` reports tiles.

    ``executor`` runs the distance tiles (default: threads here; see
    :mod:`mlmg.construct.executors`), ``cache`` keeps finished ones for a resumed build."""
    params = project.config.build
    k = params.window
    for clip in project.clips:
        if clip.n_frames < k + 1:
            raise BuildError(
                f"clip {clip.name!r} has {clip.n_frames} frames, fewer than the window ({k}) + 1; "
                "drop it from the config or lower build.window"
            )
    timings: dict[str, dict[str, float]] = {}
    t0 = time.perf_counter()
    clouds = _layer_clouds(project)
    fk_seconds = time.perf_counter() - t0
    n_clips = len(project.clips)
    lengths = np.array([c.n_frames for c in project.clips])
    layers: list[LayerGraph] = []
    for li, layer in enumerate(project.layers):
        t_layer: dict[str, float] = {}
        t = time.perf_counter()
        members = project.members(li)
        if members.size == 0:
            raise BuildError(f"layer {layer.name!r} has no clips (every clip excludes it)")
        points = [clouds[li][c] for c in members]
        clouds[li] = []  # the scan's list is the last reference: freed with it
        t_layer["points"] = time.perf_counter() - t

        def report(done: int, total: int, name: str = layer.name) -> None:
            if progress is not None:
                progress(name, done, total)

        own = project.config.layers[li].threshold
        base = own if own is not None else params.threshold
        # with a threshold in units, minima above every bound in force are of no use: drop them
        # in the scan (a quantile needs the scan's histogram first, so it keeps them all)
        keep_below = None if base is None else project.pair_thresholds(li, base)[np.ix_(members, members)]
        t = time.perf_counter()
        result = scan(
            points,
            project.weights[li][cloud_mask(project.skeleton, layer)],
            k,
            align=project.parents[li] < 0,
            keep_below=keep_below,
            oms_segment=params.oms_segment,
            same_clip_gap=params.same_clip_gap,
            tile=params.tile,
            progress=report,
            **scan_options(project, li, members, executor, cache),
        )
        t_layer["distance"] = time.perf_counter() - t
        t = time.perf_counter()
        threshold = pick_threshold(result.minima_quantile, base, None if own is not None else params.threshold_quantile)
        table = make_transitions(
            members[result.clip_a],
            result.frame_a,
            members[result.clip_b],
            result.frame_b,
            result.rms,
            result.theta,
            result.x0,
            result.z0,
            threshold=threshold,
            allowed=project.allowed_pairs(li),
            pair_threshold=project.pair_thresholds(li, threshold),
            members=members,
            layer=layer.name,
            quantile_of_minima=result.minima_quantile,
            direction=result.direction,
        )
        t_layer["candidates"] = time.perf_counter() - t
        t = time.perf_counter()
        graph = build_graph(layer.name, table, lengths, k)
        if graph.n_nodes == 0 or graph.transitions.size == 0:
            raise BuildError(f"layer {layer.name!r}: no strongly connected part remains; raise the threshold")
        level = motion_level(graph, n_clips)
        t_layer["scc_and_paths"] = time.perf_counter() - t
        oms = np.full((n_clips, n_clips), np.inf)
        oms[np.ix_(members, members)] = result.oms
        layers.append(
            LayerGraph(
                layer=layer,
                parent=project.parents[li],
                weights=project.weights[li],
                threshold=threshold,
                members=members,
                tags=[project.tags(c, li) for c in range(n_clips)],
                graph=graph,
                level=level,
                oms=oms,
            )
        )
        timings[layer.name] = t_layer
        del points, result, table  # a large layer's candidates must not outlive it into the next scan
    return MultiLayerGraph(
        name=project.config.name,
        skeleton=project.skeleton,
        clips=project.clips,
        layers=layers,
        window=k,
        oms_segment=params.oms_segment,
        build_info={"fk_seconds": fk_seconds, "layers": timings, "frames": int(lengths.sum())},
    )
