"""A loaded project: the config resolved against the clips' skeleton.

This is where names meet data: layer roots and weights must name real joints, layers must nest
(the thesis' rule that only nested graphs combine), and every clip must share one skeleton.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mlmg.errors import ConfigError, MlmgError
from mlmg.motion.axes import detect_up, to_y_up
from mlmg.motion.clip import Clip, check_same_skeleton
from mlmg.motion.clipfiles import is_gltf, load_clip_files
from mlmg.motion.resample import MAX_UPSAMPLE, nominal_rate, resample, same_rate
from mlmg.motion.skeleton import Layer, Skeleton
from mlmg.names import NameIndex, did_you_mean
from mlmg.project.config import (
    MAX_CUT_SHARE,
    ClipConfig,
    FrameParams,
    ProjectConfig,
    TransitionRule,
    clip_paths,
    load_config,
    matches,
)


def layer_parents(layers: list[Layer]) -> list[int]:
    """Each layer's parent index (-1 for the root): the smallest layer that contains it.

    Exactly one layer may be the root (contain all others); two layers that share joints
    without one containing the other cannot be combined, so they are an error.
    """
    for a in range(len(layers)):
        for b in range(a + 1, len(layers)):
            la, lb = layers[a], layers[b]
            if la.overlaps(lb) and not (la.contains(lb) or lb.contains(la)):
                raise ConfigError(
                    f"layers {la.name!r} and {lb.name!r} share joints but neither contains the other; "
                    "layers must nest (use 'exclude' to split them)"
                )
            if set(la.joints) == set(lb.joints):
                raise ConfigError(f"layers {la.name!r} and {lb.name!r} have the same joints")
    parents = []
    for i, layer in enumerate(layers):
        holders = [j for j, other in enumerate(layers) if j != i and other.contains(layer)]
        parents.append(min(holders, key=lambda j: len(layers[j].joints)) if holders else -1)
    roots = [layers[i].name for i, p in enumerate(parents) if p < 0]
    if len(roots) != 1:
        raise ConfigError(
            f"exactly one layer must contain all the others (the root graph); found {len(roots)}: " + ", ".join(roots)
        )
    return parents


def project_rate(rates: list[float], frames: list[int]) -> float:
    """The rate most of the clips' time is captured at (ties: the higher rate), for a config
    that names none: resampling the fewest seconds, and never throwing detail away on a tie."""
    time: dict[float, float] = {}
    for rate, n in zip(rates, frames, strict=True):
        key = next((r for r in time if same_rate(r, rate)), rate)
        time[key] = time.get(key, 0.0) + n / rate
    return nominal_rate(max(time, key=lambda r: (time[r], r)))


@dataclass(eq=False)
class Project:
    """Config + clips + layers, ready to build."""

    config: ProjectConfig
    path: Path
    clips: list[Clip]
    layers: list[Layer]
    parents: list[int]
    weights: list[np.ndarray]
    frames: FrameParams
    resampled: dict[str, float] = field(default_factory=dict)  # clip name -> the rate it was captured at

    @property
    def up_detected(self) -> bool:
        """Whether the files' up axis (the skeleton's ``up``) was detected rather than given."""
        return self.config.up == "auto"

    @property
    def skeleton(self) -> Skeleton:
        return self.clips[0].skeleton

    @property
    def root_layer(self) -> int:
        return self.parents.index(-1)

    def layer_index(self, name: str) -> int:
        return NameIndex([layer.name for layer in self.layers], "layer").find(name)

    def tags(self, clip: int, layer: int) -> tuple[str, ...]:
        """A clip's tags on a layer: its per-layer tags if given, else the clip's own, then the
        tags of the tag groups that hold it on that layer."""
        cfg = self.config.clips[clip]
        name = self.layers[layer].name.lower()
        own = next((tags for key, tags in cfg.layer_tags.items() if key.lower() == name), cfg.tags)
        grouped = tuple(
            g.tag
            for g in self.config.tag_groups
            if (not g.layers or name in {x.lower() for x in g.layers})
            and any(matches(p, self.clips[clip].name, ()) for p in g.clips)
        )
        return own + tuple(t for t in dict.fromkeys(grouped) if t.lower() not in {x.lower() for x in own})

    def members(self, layer: int) -> np.ndarray:
        """Indices of the clips that take part in a layer's graph."""
        name = self.layers[layer].name.lower()
        keep = [i for i, c in enumerate(self.config.clips) if name not in {x.lower() for x in c.exclude_layers}]
        return np.array(keep, dtype=np.int64)

    def _rules(self, layer: int) -> tuple[list[TransitionRule], Callable[[tuple[str, ...]], np.ndarray]]:
        """The transition rules that apply to a layer, and a matcher from patterns to clips."""
        n = len(self.clips)
        name = self.layers[layer].name.lower()
        rules = [r for r in self.config.transitions if not r.layers or name in {x.lower() for x in r.layers}]
        names = [c.name for c in self.clips]
        tags = [self.tags(i, layer) + self.config.clips[i].tags for i in range(n)]

        def group(patterns: tuple[str, ...]) -> np.ndarray:
            return np.array([any(matches(p, names[i], tags[i]) for p in patterns) for i in range(n)])

        return rules, group

    def pair_thresholds(self, layer: int, base: float) -> np.ndarray:
        """A clips x clips matrix of RMS thresholds: ``base``, except where a rule sets one."""
        n = len(self.clips)
        out = np.full((n, n), base)
        rules, group = self._rules(layer)
        for r in rules:
            if r.rule == "threshold":
                a, b = group(r.between), group(r.and_)
                out[np.outer(a, b) | np.outer(b, a)] = r.threshold
        return out

    def allowed_pairs(self, layer: int) -> np.ndarray:
        """A clips x clips boolean matrix: may a transition join clip a to clip b on this layer?"""
        n = len(self.clips)
        allowed = np.ones((n, n), dtype=bool)
        rules, group = self._rules(layer)

        allows = [r for r in rules if r.rule == "allow"]
        if allows:
            allowed[:] = np.eye(n, dtype=bool)
            for r in allows:
                a, b = group(r.between), group(r.and_)
                allowed |= np.outer(a, b) | np.outer(b, a)
        for r in rules:
            if r.rule == "forbid":
                a, b = group(r.between), group(r.and_)
                allowed &= ~(np.outer(a, b) | np.outer(b, a))
        return allowed


def _part(clip: Clip, cfg: ClipConfig, where: str, path: Path) -> Clip:
    """The frames of ``clip`` from ``cfg.start`` to ``cfg.end`` seconds (the whole clip without
    them), as a clip of its own; a ConfigError if that is not inside the file."""
    first, stop = _bounds(clip, cfg)
    past = ("start", cfg.start) if first >= clip.n_frames else ("end", cfg.end) if stop > clip.n_frames else None
    if past is not None:
        raise ConfigError(
            f"{where}: {past[0]} = {past[1]:g} s is past the end of {cfg.file}, which lasts {clip.duration:.4g} s "
            f"({clip.n_frames} frames at {clip.fps:g} fps)",
            path,
        )
    return clip.frames(first, stop)


def _bounds(clip: Clip, cfg: ClipConfig) -> tuple[int, int]:
    """The frames ``cfg`` cuts from ``clip``: [first, stop)."""
    first = 0 if cfg.start is None else round(cfg.start * clip.fps)
    stop = clip.n_frames if cfg.end is None else round(cfg.end * clip.fps)
    return first, max(stop, first + 1)


def _animation(clips: list[Clip], cfg: ClipConfig, where: str, path: Path) -> Clip:
    """The clip of a file that ``cfg`` names: a BVH file's one, or a glTF file's ``animation``."""
    if cfg.animation is None:
        if len(clips) > 1:
            names = ", ".join(repr(c.name) for c in clips[:5]) + (" ..." if len(clips) > 5 else "")
            raise ConfigError(f"{where}: {cfg.file} holds {len(clips)} animations ({names}); say which with "
                              "animation = NAME", path)
        return clips[0]
    if not is_gltf(cfg.file):
        raise ConfigError(f"{where}: animation = {cfg.animation!r}, but {cfg.file} is a BVH file (one clip)", path)
    for clip in clips:
        if clip.name == cfg.animation:
            return clip
    names = [c.name for c in clips]
    raise ConfigError(f"{where}: {cfg.file} has no animation named {cfg.animation!r}"
                      f"{did_you_mean(cfg.animation, names)}", path)


def _check_cut_share(config: ProjectConfig, sources: list[Clip], path: Path) -> None:
    """Refuse, before any frame is copied, cuts of one clip that hold more than ``MAX_CUT_SHARE``
    times its frames: cuts may overlap a little, but many copies of the same motion only make the
    build compare it with itself (3,000 cuts of one take made 1.4 GB of copies)."""
    held = Counter[int]()
    for cfg, source in zip(config.clips, sources, strict=True):
        first, stop = _bounds(source, cfg)
        held[id(source)] += min(stop, source.n_frames) - min(first, source.n_frames)
    for cfg, source in zip(config.clips, sources, strict=True):
        n, frames = source.n_frames, held.pop(id(source), 0)
        if frames > MAX_CUT_SHARE * n:
            count = sum(s is source for s in sources)
            raise ConfigError(
                f"{count:,} clips cut {frames:,} frames from {Path(cfg.file).name}, which has {n:,}: the clips of one "
                f"file may hold at most {MAX_CUT_SHARE} times its frames (overlapping cuts repeat the same motion)",
                path,
            )


def _check_upsampling(clips: list[Clip], fps: float, path: Path) -> None:
    """Refuse, before any frame is made, a project rate more than MAX_UPSAMPLE times a clip's:
    nearly every frame would be invented (a 0.01 fps clip at 30 fps is 3,000 frames of one pose),
    and the build's time grows with the square of the frames."""
    slowest = min(clips, key=lambda c: c.fps)
    if fps > MAX_UPSAMPLE * slowest.fps:
        raise ConfigError(
            f"the project plays at {fps:g} fps, {fps / slowest.fps:.3g} times the {slowest.fps:.4g} fps of clip "
            f"{slowest.name!r}: mlmg resamples a clip to at most {MAX_UPSAMPLE:g} times its own rate "
            "(a lower build.fps, or that clip left out)",
            path,
        )


def load_project(path: str | Path) -> Project:
    """Read a config and its clips, and resolve layers, weights and tags against the skeleton."""
    path = Path(path)
    config = load_config(path)
    files = clip_paths(config, path)
    for cfg, file in zip(config.clips, files, strict=True):
        if not file.exists():  # a FIFO or a device exists: load_bvh says what it is
            raise ConfigError(f"clip file {cfg.file!r} not found (looked for {file})", path)
    spelled: dict[Path, Path] = {}  # one file however its clips spell its path, named as first spelled
    files = [spelled.setdefault(file.resolve(), file) for file in files]
    unique = list(dict.fromkeys(files))
    read = dict(zip(unique, load_clip_files(unique), strict=True))  # each file once, however many clips cut it
    sources = [_animation(read[file], cfg, f"clips[{i}]", path)
               for i, (cfg, file) in enumerate(zip(config.clips, files, strict=True))]
    check_same_skeleton(list({id(s): s for s in sources}.values()))
    _check_cut_share(config, sources, path)
    uses = Counter(id(s) for s in sources)
    clips = []
    for i, (cfg, source, name) in enumerate(zip(config.clips, sources, config.clip_names(), strict=True)):
        shared = uses[id(source)] > 1 or cfg.start is not None or cfg.end is not None
        clip = _part(source, cfg, f"clips[{i}]", path) if shared else source
        clip.name = name
        clip.tags = cfg.tags
        clips.append(clip)
    up = detect_up(clips) if config.up == "auto" else config.up
    clips = [to_y_up(c, up) for c in clips]
    fps = config.build.fps or project_rate([c.fps for c in clips], [c.n_frames for c in clips])
    try:  # before any resampling: a rate that gives too many frames is refused without making them
        frames = config.build.in_frames(fps)
    except ConfigError as exc:
        raise ConfigError(exc.message, path) from None
    resampled = {c.name: c.fps for c in clips if not same_rate(c.fps, fps)}
    _check_upsampling(clips, fps, path)
    clips = [resample(c, fps) if c.name in resampled else c for c in clips]
    skeleton = clips[0].skeleton
    layers, weights = [], []
    for lc in config.layers:
        try:
            layer = Layer.from_root(skeleton, lc.name, lc.root, lc.exclude)
        except MlmgError as exc:
            raise ConfigError(f"layer {lc.name!r}: {exc}", path) from None
        w = skeleton.figure_weights[list(layer.joints)]
        for joint, value in lc.weights.items():
            try:
                j = skeleton.index(joint)
            except MlmgError as exc:
                raise ConfigError(f"layer {lc.name!r} weights: {exc}", path) from None
            if j not in layer.joints:
                message = f"layer {lc.name!r} weights joint {joint!r}, which is not in the layer"
                raise ConfigError(message, path)
            w[layer.joints.index(j)] = value
        if w.sum() <= 0:
            raise ConfigError(f"layer {lc.name!r}: all joint weights are zero", path)
        layers.append(layer)
        weights.append(w)
    try:
        parents = layer_parents(layers)
    except ConfigError as exc:
        raise ConfigError(exc.message, path) from None
    project = Project(
        config=config,
        path=path,
        clips=clips,
        layers=layers,
        parents=parents,
        weights=weights,
        frames=frames,
        resampled=resampled,
    )
    _check_rules_allow_some(project)
    return project


def _check_rules_allow_some(project: Project) -> None:
    """Refuse, before any distance is computed, a layer whose [[transitions]] rules forbid every
    pair of its clips: no threshold gives it a transition, so the build's threshold hint would mislead."""
    for li, layer in enumerate(project.layers):
        members = project.members(li)
        if members.size and not project.allowed_pairs(li)[np.ix_(members, members)].any():
            raise ConfigError(f"the [[transitions]] rules forbid every pair of clips on layer {layer.name!r} (a clip "
                              "with itself too), so no threshold gives it a transition", project.path)  # fmt: skip
