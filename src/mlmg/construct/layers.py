"""Build every layer's graph from one loaded project: forward kinematics once, then per layer the
tiled distance pass (candidates and OMS block minima together), the threshold (given, a quantile,
or chosen for connectivity), bridges, transitions, SCC pruning and the motion-level shortest
paths."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from mlmg.construct.connectivity import (
    Connector,
    Layout,
    bridges_of,
    choose_threshold,
    coverage_curve,
    explain_lost,
    figure_height,
    find_bridges,
)
from mlmg.construct.distance import scan
from mlmg.construct.distance.cache import TileCache
from mlmg.construct.motion_level import motion_level
from mlmg.construct.plan import scan_options
from mlmg.construct.prune import build_graph
from mlmg.construct.transitions import (
    BRIDGE_PENALTY,
    Candidates,
    check_some_transition,
    pick_threshold,
    sorted_table,
)
from mlmg.errors import BuildError
from mlmg.graph.connectivity import Connectivity
from mlmg.graph.feet import FootData
from mlmg.graph.multilayer import LayerGraph, MultiLayerGraph
from mlmg.graph.transitions import TransitionTable
from mlmg.motion.clip import cloud_mask, layer_points
from mlmg.project import Project

Progress = Callable[[str, int, int], None]
DIAGNOSTIC_REACH = 1.5  # with a threshold given, minima up to this x it are kept to explain lost clips


def _layer_clouds(project: Project) -> tuple[list[list[np.ndarray]], list[np.ndarray]]:
    """Every layer's point cloud of every clip (per layer, per clip) and every clip's world
    positions, forward kinematics once per clip. The world rotations are dropped as soon as a
    clip's clouds are taken (on a large library they are several times the size of the clouds);
    the positions stay for the figure's height and the feet."""
    clouds: list[list[np.ndarray]] = [[] for _ in project.layers]
    positions: list[np.ndarray] = []
    for clip in project.clips:
        world = clip.global_transforms()
        for li, layer in enumerate(project.layers):
            clouds[li].append(layer_points(*world, project.skeleton, layer))
        positions.append(world[1])
    return clouds, positions


def build_multilayer(
    project: Project, progress: Progress | None = None, *, executor=None, cache: TileCache | None = None
) -> MultiLayerGraph:
    """The multi-layered graph of a project; ``progress(layer, done, total)`` reports tiles.

    ``executor`` runs the distance tiles (default: threads here; see
    :mod:`mlmg.construct.executors`), ``cache`` keeps finished ones for a resumed build."""
    params = project.config.build
    k = project.frames.window
    for clip in project.clips:
        if clip.n_frames < k + 1:
            raise BuildError(
                f"clip {clip.name!r} has {clip.n_frames} frames, fewer than the window ({k}) + 1; "
                "drop it from the config or shorten build.window_seconds"
            )
    timings: dict[str, dict[str, float]] = {}
    t0 = time.perf_counter()
    clouds, positions = _layer_clouds(project)
    fk_seconds = time.perf_counter() - t0
    n_clips = len(project.clips)
    lengths = np.array([c.n_frames for c in project.clips])
    root = project.layers[project.root_layer]
    body = np.asarray(root.joints)[cloud_mask(project.skeleton, root)]
    height = figure_height(positions, body)
    ceiling = params.ceiling if params.ceiling is not None else params.ceiling_fraction * height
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
        quantile = None if own is not None else params.threshold_quantile
        mode = "fixed" if base is not None else "quantile" if quantile is not None else "auto"
        rule_limit = project.pair_thresholds(li, np.nan)
        rules = float(np.nanmax(rule_limit, initial=0.0))
        # keep the minima up to every bound in force: the ceiling when choosing, else the given
        # threshold with room for the diagnostics to say what would keep a lost clip; a
        # quantile needs the scan's histogram first, so it keeps them all
        if mode == "auto":
            keep_below: float | None = max(ceiling, rules)
        elif mode == "fixed":
            keep_below = max(base, rules, min(ceiling, DIAGNOSTIC_REACH * base))
        else:
            keep_below = None
        t = time.perf_counter()
        result = scan(
            points,
            project.weights[li][cloud_mask(project.skeleton, layer)],
            k,
            align=project.parents[li] < 0,
            keep_below=keep_below,
            oms_segment=project.frames.oms_segment,
            same_clip_gap=project.frames.same_clip_gap,
            tile=params.tile,
            progress=report,
            **scan_options(project, li, members, executor, cache),
        )
        t_layer["distance"] = time.perf_counter() - t
        t = time.perf_counter()
        cands = Candidates.from_pairs(
            members[result.clip_a], result.frame_a, members[result.clip_b], result.frame_b,
            result.rms, result.theta, result.x0, result.z0,
            allowed=project.allowed_pairs(li), rule_limit=rule_limit, direction=result.direction,
        )  # fmt: skip
        conn = Connector(cands, Layout(members, lengths, k))
        if mode == "auto":
            threshold, accepted = choose_threshold(conn, params.coverage, ceiling)
        else:
            threshold = pick_threshold(result.minima_quantile, base, quantile)
            accepted = conn.count_below(threshold)
        keep = cands.accepted(threshold)
        check_some_transition(keep & (cands.forward | cands.backward), threshold, layer.name, result.minima_quantile)
        t_layer["threshold"] = time.perf_counter() - t
        t = time.perf_counter()
        picks = find_bridges(conn, keep, threshold, ceiling) if mode == "auto" else np.zeros(0, dtype=np.int64)
        bridged = np.zeros(cands.size, dtype=bool)
        bridged[picks] = True
        table = sorted_table(
            TransitionTable.concat([cands.table(keep, threshold), cands.table(bridged, threshold, BRIDGE_PENALTY)])
        )
        t_layer["bridges"] = time.perf_counter() - t
        t = time.perf_counter()
        graph = build_graph(layer.name, table, lengths, k)
        if graph.n_nodes == 0 or graph.transitions.size == 0:
            raise BuildError(f"layer {layer.name!r}: no strongly connected part remains; raise the threshold")
        level = motion_level(graph, n_clips)
        t_layer["scc_and_paths"] = time.perf_counter() - t
        t = time.perf_counter()
        curve = coverage_curve(conn, max(ceiling, threshold), (threshold,))
        connectivity = Connectivity(
            mode=mode,
            threshold=threshold,
            ceiling=ceiling,
            height=height,
            target=params.coverage,
            reach=float(keep_below if keep_below is not None else cands.rms.max(initial=threshold)),
            curve=curve,
            bridges=bridges_of(cands, picks),
            lost=explain_lost(conn, accepted, conn.components(keep | bridged), conn.at(accepted)),
        )
        t_layer["diagnostics"] = time.perf_counter() - t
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
                connectivity=connectivity,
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
        oms_segment=project.frames.oms_segment,
        build_info={
            "fk_seconds": fk_seconds,
            "layers": timings,
            "frames": int(lengths.sum()),
            "fps": project.frames.fps,
            "resampled": project.resampled,
            "up_detected": project.up_detected,  # the axis itself is the skeleton's (Skeleton.up)
        },
        feet=FootData.from_clips(project.skeleton, project.clips, positions),
    )
