"""The multi-layered motion graph: the clips' motion, one motion graph per layer, the layer tree,
OMS tables and motion-level shortest paths. This is what a .mlmg file holds and what the run
time reads; it needs no BVH file.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace

import numpy as np

from mlmg.graph.connectivity import Connectivity
from mlmg.graph.feet import FootData
from mlmg.graph.layer_tree import LayerTree
from mlmg.graph.motion_graph import GraphStats, MotionGraph
from mlmg.graph.motion_level import MotionLevel
from mlmg.graph.plausibility import Plausibility
from mlmg.graph.transitions import TransitionTable
from mlmg.graph.validate import check_parts
from mlmg.motion.clip import Clip
from mlmg.motion.helpers import aligned_joints, helper_targets
from mlmg.motion.skeleton import Layer, Skeleton
from mlmg.names import NameIndex

# build_info entries that are wall-clock times: kept in memory for the build's report, never in
# meta.json, so the same build gives the same graph (`mlmg build` keeps the profile in the
# manifest: mlmg.graph.store)
TIMINGS = frozenset({"profile", "seconds"})
# transition columns the file leaves out: a transition's nodes (trans_src, trans_dst) give them
NODE_COLUMNS = ("src_clip", "src_frame", "dst_clip", "dst_frame")


def _transition_table(arrays: dict[str, np.ndarray], prefix: str, window: int) -> TransitionTable:
    """A layer's transitions; where and when they leave and land come from the nodes they join
    (schema 1 files stored those columns too)."""
    columns = {k.removeprefix(prefix + "transitions/"): v for k, v in arrays.items()
               if k.startswith(prefix + "transitions/")}
    if "src_clip" not in columns:
        node_clip, node_frame = arrays[prefix + "node_clip"], arrays[prefix + "node_frame"]
        src, dst = arrays[prefix + "trans_src"], arrays[prefix + "trans_dst"]
        columns |= {"src_clip": node_clip[src], "src_frame": node_frame[src], "dst_clip": node_clip[dst],
                    "dst_frame": node_frame[dst] - np.int32(window)}
    return TransitionTable.from_arrays(columns)


def _level(arrays: dict[str, np.ndarray], prefix: str) -> MotionLevel:
    """A layer's clip-to-clip paths; the cheapest-transition table as its finite entries (schema 1
    files kept it dense)."""
    dist, pred = arrays[prefix + "level_dist"], arrays[prefix + "level_pred"]
    if prefix + "level_cost" in arrays:
        return MotionLevel.from_dense(arrays[prefix + "level_cost"], dist, pred)
    return MotionLevel(arrays[prefix + "level_cost_pairs"], arrays[prefix + "level_cost_values"], dist, pred)


@dataclass(eq=False)
class LayerGraph:
    """One layer: its joints, place in the tree, graph, OMS table and motion-level paths."""

    layer: Layer
    parent: int
    weights: np.ndarray
    threshold: float
    members: np.ndarray
    tags: list[tuple[str, ...]]
    graph: MotionGraph
    level: MotionLevel
    oms: np.ndarray
    connectivity: Connectivity | None = None  # None in files from before it was recorded
    plausibility: Plausibility | None = None  # child layers; None in files before schema 4 and for the root

    @property
    def name(self) -> str:
        return self.layer.name

    def clips_in_graph(self) -> np.ndarray:
        return self.graph.clips_present()


@dataclass(eq=False)
class MultiLayerGraph:
    """Everything the run time needs, in memory."""

    name: str
    skeleton: Skeleton
    clips: list[Clip]
    layers: list[LayerGraph]
    window: int
    oms_segment: int
    build_info: dict = field(default_factory=dict)
    feet: FootData | None = None  # contacts per clip frame; made from the clips if not given

    def __post_init__(self) -> None:
        if self.feet is None:
            self.feet = FootData.from_clips(self.skeleton, self.clips)

    @property
    def fps(self) -> float:
        return self.clips[0].fps

    @functools.cached_property
    def clip_names(self) -> tuple[str, ...]:
        """Every clip's name, made once (looked up per clip by the resolver, the server, reports)."""
        return tuple(c.name for c in self.clips)

    @functools.cached_property
    def aligned_joints(self) -> tuple:
        """The joints an alignment moves, with their parents' chains (``motion.helpers``)."""
        return aligned_joints(self.skeleton, [c.rotations for c in self.clips], [c.translations for c in self.clips])

    @functools.cached_property
    def helper_targets(self) -> tuple:
        """The helper joints that copy a joint of the figure, with it (``motion.helpers``)."""
        return helper_targets(self.skeleton, [c.rotations for c in self.clips], [c.translations for c in self.clips])

    @functools.cached_property
    def tree(self) -> LayerTree:
        return LayerTree.from_parents([lg.parent for lg in self.layers])

    @functools.cached_property
    def layer_names(self) -> NameIndex:
        return NameIndex([lg.name for lg in self.layers], "layer")

    @functools.cached_property
    def clip_lookup(self) -> NameIndex:
        return NameIndex(self.clip_names, "clip")

    @property
    def root_layer(self) -> int:
        return self.tree.root

    def layer_index(self, name: str) -> int:
        return self.layer_names.find(name)

    def clip_index(self, name: str) -> int:
        return self.clip_lookup.find(name)

    def shared_joints(self, one: int, other: int) -> np.ndarray:
        """The joints two layers both hold: all of the smaller where they nest, none for parts side
        by side (a file's layers that do not nest may still share some)."""
        return np.intersect1d(self.layers[one].layer.joints, self.layers[other].layer.joints)

    # --- (de)serialization into JSON metadata + named arrays, used by mlmg.graph.store -----------

    def to_parts(self) -> tuple[dict, dict[str, np.ndarray | list[np.ndarray]]]:
        sk = self.skeleton
        arrays: dict[str, np.ndarray | list[np.ndarray]] = {
            "skeleton/parents": sk.parents,
            "skeleton/offsets": sk.offsets,
            "clips/lengths": np.array([c.n_frames for c in self.clips], dtype=np.int64),
            # lists: rows written one clip after another, never concatenated (see store)
            "clips/rotations": [c.rotations for c in self.clips],
            "clips/translations": [c.translations for c in self.clips],
            "clips/channel_values": _channel_table(self.clips, sk.n_channels),
            # files of one set differ in OFFSETs their position channels replace and in End Sites:
            # each clip keeps its own, so it writes back as it was read
            "clips/offsets": np.stack([c.skeleton.offsets for c in self.clips]),
        }
        arrays.update(self.feet.arrays())
        layers_meta = []
        for i, lg in enumerate(self.layers):
            g = lg.graph
            prefix = f"layers/{i}/"
            arrays[prefix + "joints"] = np.array(lg.layer.joints, dtype=np.int64)
            arrays[prefix + "weights"] = lg.weights
            arrays[prefix + "members"] = lg.members
            arrays[prefix + "node_clip"] = g.node_clip
            arrays[prefix + "node_frame"] = g.node_frame
            arrays[prefix + "trans_src"] = g.trans_src
            arrays[prefix + "trans_dst"] = g.trans_dst
            for key, value in g.transitions.arrays().items():
                if key not in NODE_COLUMNS:  # the nodes say them: see _transition_table
                    arrays[prefix + "transitions/" + key] = value
            arrays[prefix + "level_cost_pairs"] = lg.level.pairs  # clip pairs a transition joins: few
            arrays[prefix + "level_cost_values"] = lg.level.values
            arrays[prefix + "level_dist"] = lg.level.dist
            arrays[prefix + "level_pred"] = lg.level.pred
            arrays[prefix + "oms"] = lg.oms
            arrays[prefix + "coverage_before"] = g.before.coverage
            arrays[prefix + "coverage_after"] = g.after.coverage
            before = {k: v for k, v in g.before.as_dict().items() if k != "coverage"}
            after = {k: v for k, v in g.after.as_dict().items() if k != "coverage"}
            layer_meta = {
                "name": lg.name,
                "root": lg.layer.root,
                "exclude": list(lg.layer.exclude),
                "parent": lg.parent,
                "threshold": lg.threshold,
                "tags": [list(t) for t in lg.tags],
                "before": before,
                "after": after,
            }
            if lg.connectivity is not None:
                layer_meta["connectivity"] = lg.connectivity.to_meta()
                arrays[prefix + "connectivity_curve"] = lg.connectivity.curve
            if lg.plausibility is not None:
                layer_meta["plausibility"] = lg.plausibility.to_meta()
                arrays.update(lg.plausibility.arrays(prefix))
            layers_meta.append(layer_meta)
        meta = {
            "name": self.name,
            "window": self.window,
            "oms_segment": self.oms_segment,
            "skeleton": {
                "names": list(sk.names),
                "channels": [list(c) for c in sk.channels],
                "end_sites": _end_sites_json(sk),
                "up": sk.up,
            },
            "clips": [
                {
                    "name": c.name,
                    "fps": c.fps,
                    "tags": list(c.tags),
                    "source": c.source,
                    "channel_values": c.channel_values is not None,
                    "end_sites": None if c.skeleton.end_sites == sk.end_sites else _end_sites_json(c.skeleton),
                }
                for c in self.clips
            ],
            "layers": layers_meta,
            "build_info": {k: v for k, v in self.build_info.items() if k not in TIMINGS},
        }
        return meta, arrays

    @classmethod
    def from_parts(cls, meta: dict, arrays: dict[str, np.ndarray]) -> MultiLayerGraph:
        """The graph of a file's parts, checked first (mlmg.graph.validate.PartsError if unfit)."""
        check_parts(meta, arrays)
        sm = meta["skeleton"]
        skeleton = Skeleton(
            names=tuple(sm["names"]),
            parents=arrays["skeleton/parents"],
            offsets=arrays["skeleton/offsets"],
            channels=tuple(tuple(c) for c in sm["channels"]),
            end_sites=_end_sites(sm["end_sites"]),
            up=sm.get("up", "y"),  # files before it was kept were Y-up
        )
        lengths = arrays["clips/lengths"]
        starts = np.concatenate([[0], np.cumsum(lengths)])
        rotations, translations = arrays["clips/rotations"], arrays["clips/translations"]
        tables = _split_channel_table(meta["clips"], lengths, arrays.get("clips/channel_values"), skeleton.n_channels)
        clip_offsets = arrays.get("clips/offsets")  # absent in schema 1 files: every clip has the graph's
        if clip_offsets is not None and clip_offsets.shape != (len(meta["clips"]), *skeleton.offsets.shape):
            raise ValueError(f"clips/offsets has shape {clip_offsets.shape}, not one skeleton's offsets per clip")
        clips = [
            Clip(
                skeleton=_clip_skeleton(
                    skeleton, None if clip_offsets is None else clip_offsets[i], cm.get("end_sites")
                ),
                rotations=rotations[starts[i] : starts[i + 1]],
                translations=translations[starts[i] : starts[i + 1]],
                fps=cm["fps"],
                name=cm["name"],
                tags=tuple(cm["tags"]),
                source=cm.get("source"),  # schema 1 files kept no source and no channel table
                channel_values=tables[i],
            )
            for i, cm in enumerate(meta["clips"])
        ]
        layers = []
        for i, lm in enumerate(meta["layers"]):
            prefix = f"layers/{i}/"
            table = _transition_table(arrays, prefix, meta["window"])
            graph = MotionGraph(
                layer=lm["name"],
                window=meta["window"],
                clip_lengths=lengths,
                node_clip=arrays[prefix + "node_clip"],
                node_frame=arrays[prefix + "node_frame"],
                transitions=table,
                trans_src=arrays[prefix + "trans_src"],
                trans_dst=arrays[prefix + "trans_dst"],
                before=GraphStats(**lm["before"], coverage=arrays[prefix + "coverage_before"]),
                after=GraphStats(**lm["after"], coverage=arrays[prefix + "coverage_after"]),
            )
            layer = Layer(
                name=lm["name"],
                root=lm["root"],
                joints=tuple(int(j) for j in arrays[prefix + "joints"]),
                exclude=tuple(lm["exclude"]),
            )
            layers.append(
                LayerGraph(
                    layer=layer,
                    parent=lm["parent"],
                    weights=arrays[prefix + "weights"],
                    threshold=lm["threshold"],
                    members=arrays[prefix + "members"],
                    tags=[tuple(t) for t in lm["tags"]],
                    graph=graph,
                    level=_level(arrays, prefix),
                    oms=arrays[prefix + "oms"],
                    connectivity=(
                        Connectivity.from_meta(lm["connectivity"], arrays[prefix + "connectivity_curve"])
                        if "connectivity" in lm
                        else None
                    ),
                    plausibility=(
                        Plausibility.from_parts(lm["plausibility"], arrays, prefix, len(clips))
                        if "plausibility" in lm
                        else None
                    ),
                )
            )
        return cls(
            name=meta["name"],
            skeleton=skeleton,
            clips=clips,
            layers=layers,
            window=meta["window"],
            oms_segment=meta["oms_segment"],
            build_info=meta.get("build_info", {}),
            feet=FootData.from_arrays(arrays, starts) if "feet/contacts" in arrays else None,
        )


def _channel_table(clips: list[Clip], n_channels: int) -> list[np.ndarray]:
    """The BVH channel values of the clips that keep them, as rows to stack (F_total, C): an
    unchanged clip is then written back token for token after a save and a load."""
    tables = [c.channel_values for c in clips if c.channel_values is not None]
    return tables or [np.zeros((0, n_channels))]


def _split_channel_table(
    clips_meta: list[dict], lengths: np.ndarray, table: np.ndarray | None, n_channels: int
) -> list[np.ndarray | None]:
    """Each clip's rows of the stacked channel table (None for a clip saved without one)."""
    out: list[np.ndarray | None] = []
    row = 0
    for cm, n in zip(clips_meta, lengths.tolist(), strict=True):
        if not cm.get("channel_values", False):
            out.append(None)
            continue
        if table is None or table.ndim != 2 or table.shape[1] != n_channels or row + n > len(table):
            raise ValueError(f"clip {cm['name']!r}: the channel table does not hold its {n} frames")
        out.append(table[row : row + n])
        row += n
    if table is not None and row != len(table):
        raise ValueError(f"the channel table has {len(table)} rows, the clips {row}")
    return out


def _end_sites_json(skeleton: Skeleton) -> list:
    return [[list(s) for s in e] for e in skeleton.end_sites]


def _end_sites(data: list) -> tuple[tuple[tuple[float, float, float], ...], ...]:
    return tuple(tuple(tuple(s) for s in e) for e in data)


def _clip_skeleton(skeleton: Skeleton, offsets: np.ndarray | None, end_sites: list | None) -> Skeleton:
    """A clip's own skeleton: the graph's, with the clip's OFFSETs and End Sites where they differ."""
    same_offsets = offsets is None or np.array_equal(offsets, skeleton.offsets)
    if same_offsets and end_sites is None:
        return skeleton
    return replace(
        skeleton,
        offsets=skeleton.offsets if same_offsets else offsets,
        end_sites=skeleton.end_sites if end_sites is None else _end_sites(end_sites),
    )
