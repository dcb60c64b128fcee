"""Build every layer's graph from one loaded project: forward kinematics once, then per layer the
phases :func:`_build_layer` names in order: scan, candidates, threshold, bridges, pruning, paths,
diagnostics, OMS; then the plausibility of every child layer's pairs (its own phase). Each one's
seconds and peak memory go into the build's profile."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from mlmg.construct.candidates import Candidates, layer_transitions
from mlmg.construct.clip_paths import motion_level
from mlmg.construct.coverage import Connector, Layout, bridges_of, coverage_curve, explain_lost, find_bridges
from mlmg.construct.distance import ScanResult, scan
from mlmg.construct.distance.cache import TileCache
from mlmg.construct.plan import scan_options
from mlmg.construct.plausibility import measure_plausibility
from mlmg.construct.profile import Profile
from mlmg.construct.prune import build_graph
from mlmg.construct.threshold import ThresholdRule, figure_height
from mlmg.errors import BuildError
from mlmg.graph.connectivity import Connectivity
from mlmg.graph.feet import FootData
from mlmg.graph.multilayer import LayerGraph, MultiLayerGraph
from mlmg.motion.clip import cloud_mask, layer_points
from mlmg.project import Project

Progress = Callable[[str, int, int], None]


def build_multilayer(
    project: Project,
    progress: Progress | None = None,
    *,
    executor=None,
    cache: TileCache | None = None,
    profile: Profile | None = None,
) -> MultiLayerGraph:
    """The multi-layered graph of a project; ``progress(layer, done, total)`` reports tiles.

    ``executor`` runs the distance tiles (default: threads here; see
    :mod:`mlmg.construct.executors`), ``cache`` keeps finished ones for a resumed build. The
    phases are lapped on ``profile`` (default: one started here), which the graph's
    ``build_info["profile"]`` holds; the caller may lap more on it, such as the save."""
    _check_windows(project)
    own = profile is None
    profile = Profile.started() if own else profile
    clouds, positions = _layer_clouds(project)
    height = figure_height(project, positions)
    profile.lap("forward kinematics")
    feet = FootData.from_clips(project.skeleton, project.clips, positions)
    del positions  # every joint's world position of every frame (200 MB at 385k frames): not held over the scans
    profile.lap("feet")
    layers = [_build_layer(project, li, clouds, height, profile, progress, executor, cache)
              for li in range(len(project.layers))]  # fmt: skip
    graph = MultiLayerGraph(
        name=project.config.name,
        skeleton=project.skeleton,
        clips=project.clips,
        layers=layers,
        window=project.frames.window,
        oms_segment=project.frames.oms_segment,
        build_info={
            "profile": profile,
            "frames": int(sum(c.n_frames for c in project.clips)),
            "fps": project.frames.fps,
            "resampled": project.resampled,
            "up_detected": project.up_detected,  # the axis itself is the skeleton's (Skeleton.up)
        },
        feet=feet,
    )
    # forward kinematics again (seconds at 385k frames) rather than every joint's positions held over the scans
    measure_plausibility(graph, [clip.global_transforms()[1] for clip in project.clips], height)
    profile.lap("plausibility")
    if own:
        profile.close()
    return graph


def _build_layer(
    project: Project,
    li: int,
    clouds: list[list[np.ndarray]],
    height: float,
    profile: Profile,
    progress: Progress | None,
    executor,
    cache: TileCache | None,
) -> LayerGraph:
    """One layer's graph, phase by phase, each lapped on ``profile``."""
    layer, k, n_clips = project.layers[li], project.frames.window, len(project.clips)
    members = project.members(li)
    if members.size == 0:
        raise BuildError(f"layer {layer.name!r} has no clips (every clip excludes it)")
    points = [clouds[li][c] for c in members]
    clouds[li] = []  # the scan's list is the last reference: freed with it
    rule = ThresholdRule.of_layer(project, li, height)

    def lap(phase: str) -> None:
        profile.lap(phase, layer.name)

    result = _scan_layer(project, li, members, points, rule.keep_below, progress, executor, cache)
    lap("scan")

    cands = Candidates.from_pairs(
        result.pairs.in_clips(members),
        allowed=project.allowed_pairs(li), rule_limit=rule.marks, direction=result.direction,
    )  # fmt: skip
    result.pairs, result.direction = result.pairs.subset(slice(0, 0)), None  # the candidates hold them now
    lengths = np.array([c.n_frames for c in project.clips])
    conn = Connector(cands, Layout(members, lengths, k))
    lap("candidates")
    threshold, accepted = rule.choose(conn, result.minima_quantile, layer.name)
    kept = cands.accepted(threshold)
    lap("threshold")

    bridged = np.zeros(cands.size, dtype=bool)
    picks = find_bridges(conn, kept, threshold, rule.rough) if rule.mode == "auto" else np.zeros(0, np.int64)
    bridged[picks] = True
    table = layer_transitions(cands, kept, bridged, threshold)
    lap("bridges")

    graph = build_graph(layer.name, table, lengths, k)
    if graph.n_nodes == 0 or graph.transitions.size == 0:
        raise BuildError(f"layer {layer.name!r}: no strongly connected part remains; raise the threshold")
    lap("pruning")
    level = motion_level(graph, n_clips)
    lap("paths")

    connectivity = Connectivity(
        mode=rule.mode,
        threshold=threshold,
        ceiling=rule.ceiling,
        height=height,
        target=rule.coverage,
        reach=rule.reach(conn, threshold),
        curve=coverage_curve(conn, max(rule.ceiling, threshold), (threshold,)),
        bridges=bridges_of(cands, picks),
        lost=explain_lost(conn, accepted, conn.components(kept | bridged), conn.at(accepted)),
    )
    lap("diagnostics")

    oms = np.full((n_clips, n_clips), np.inf)
    oms[np.ix_(members, members)] = result.oms
    lap("oms")
    return LayerGraph(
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


def _check_windows(project: Project) -> None:
    """A BuildError naming the first clip too short to hold a window and the frame after it."""
    k = project.frames.window
    for clip in project.clips:
        if clip.n_frames < k + 1:
            raise BuildError(
                f"clip {clip.name!r} has {clip.n_frames} frames, fewer than the window ({k}) + 1; "
                "drop it from the config or shorten build.window_seconds"
            )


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


def _scan_layer(
    project: Project,
    li: int,
    members: np.ndarray,
    points: list[np.ndarray],
    keep_below: float | None,
    progress: Progress | None,
    executor,
    cache: TileCache | None,
) -> ScanResult:
    """The tiled distance pass over a layer's member clips (indices in ``members`` order)."""
    layer, params = project.layers[li], project.config.build

    def report(done: int, total: int) -> None:
        if progress is not None:
            progress(layer.name, done, total)

    return scan(
        points,
        project.weights[li][cloud_mask(project.skeleton, layer)],
        project.frames.window,
        align=project.parents[li] < 0,
        keep_below=keep_below,
        oms_segment=project.frames.oms_segment,
        same_clip_gap=project.frames.same_clip_gap,
        tile=params.tile,
        progress=report,
        **scan_options(project, li, members, executor, cache),
    )
