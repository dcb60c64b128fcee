"""The project config (TOML): clips, layers, transition rules and build parameters.

Validation is pydantic's; errors are re-worded to name the file, the key path and what was
expected, because a user edits this file by hand.
"""

from __future__ import annotations

import fnmatch
import re
import tomllib
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import annotated_types
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator
from pydantic.fields import FieldInfo

from mlmg.errors import ConfigError
from mlmg.fileio import read_input
from mlmg.motion import resample
from mlmg.names import shortened

DEFAULT_CEILING_FRACTION = 0.15  # of the figure's height: no automatic transition is worse than this
# upper bounds: far above any real capture, far below what overflows an int64 or a tile's memory
MIN_FPS, MAX_FPS = int(resample.MIN_FPS), int(resample.MAX_FPS)  # the rates mlmg reads a clip at
MAX_SECONDS = 3600  # an hour: any time key
MAX_TAKE_SECONDS = 86_400  # a day: where a clip starts or ends in its file
MAX_FRAMES = 1_000_000  # any frames key
MAX_DISTANCE = 1_000_000  # thresholds and ceilings, in the skeleton's units (cm: 10 km)
MAX_TILE = 8192  # windows per side: a tile of float64 distances is then 512 MiB
MAX_KEPT = 1_000_000
MAX_WEIGHT = 1_000_000
MAX_CONFIG_BYTES = 8 << 20  # a 10,000-clip library's config is about 2 MB
MAX_CLIPS = 10_000  # a layer keeps clips x clips tables (OMS, the motion level): 800 MB each at this count
MAX_CUT_SHARE = 2  # the clips cut from one file hold at most this many times its frames
_SCHEDULER = re.compile(r"(?:(?:tcp|tls|ws|wss)://)?(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9][A-Za-z0-9.\-_]*):([0-9]{1,5})")


def scheduler_problem(address: str) -> str | None:
    """Why ``address`` is not a dask.distributed scheduler's address (``tcp://HOST:PORT``), or None."""
    match = _SCHEDULER.fullmatch(address)
    if match is not None and 1 <= int(match[2]) <= 65535:
        return None
    shown = shortened(address, 60)
    return f"a scheduler address is tcp://HOST:PORT (or tls://, ws://, wss://), the port 1 to 65535, not {shown!r}"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class BuildParams(_Strict):
    """How transitions are found; thresholds are RMS point errors in the skeleton's units.

    Times are in seconds so that one config means the same motion at any capture rate; each has
    a frames key too (``window``, ``oms_segment``, ``same_clip_gap``), and a frames key, when
    given, wins over its seconds key. Both are converted once, at the project's ``fps``.
    With neither ``threshold`` nor ``threshold_quantile``, each layer picks its own threshold:
    the smallest whose largest strongly connected component keeps ``coverage`` of the clips and
    of the frames the ceiling's component plays, never above the ceiling (``ceiling``, or ``ceiling_fraction`` of the
    figure's height); clips that still fall out are joined by bridges (see the README).
    """

    fps: float | None = Field(
        None, ge=MIN_FPS, le=MAX_FPS, description="project frame rate; default: the rate of most clip time"
    )
    window_seconds: float = Field(1 / 3, gt=0, le=MAX_SECONDS, description="time compared and blended at a transition")
    window: int | None = Field(None, ge=2, le=MAX_FRAMES, description="the same in frames; wins over window_seconds")
    threshold: float | None = Field(None, gt=0, le=MAX_DISTANCE, description="largest RMS point error of a transition")
    threshold_quantile: float | None = Field(None, gt=0, lt=1, description="or: this quantile of all local minima")
    coverage: float = Field(0.95, gt=0, le=1, description="automatic threshold: share of clips and frames played")
    ceiling: float | None = Field(
        None, gt=0, le=MAX_DISTANCE, description="automatic threshold and bridges stay below this RMS"
    )
    ceiling_fraction: float = Field(
        DEFAULT_CEILING_FRACTION, gt=0, le=1, description="default ceiling: this share of the figure's height"
    )
    oms_segment_seconds: float = Field(1 / 3, gt=0, le=MAX_SECONDS, description="segment length of the OMS table")
    oms_segment: int | None = Field(
        None, ge=1, le=MAX_FRAMES, description="the same in frames; wins over oms_segment_seconds"
    )
    same_clip_gap_seconds: float | None = Field(
        None, gt=0, le=MAX_SECONDS, description="within one clip; default: the window"
    )
    same_clip_gap: int | None = Field(None, ge=1, le=MAX_FRAMES, description="the same in frames; wins when given")
    tile: int = Field(2048, ge=64, le=MAX_TILE, description="windows per side of one distance tile")
    # scale: the transition budget (per span of time, so the same at every frame rate), where tiles
    # run, where finished ones are kept
    budget_seconds: float = Field(
        0.1, gt=0, le=MAX_SECONDS, description="span of a clip whose transitions share a budget"
    )
    # off by default: a target clip that repeats (a walk cycle) offers near-equal transitions, and
    # which of them a per-clip limit keeps changes with the frame rate (benchmarks/budget.py)
    transitions_per_clip: int = Field(
        0, ge=0, le=MAX_KEPT, description="best transitions kept per span and target clip (0: all)"
    )
    transitions_per_span: int = Field(24, ge=0, le=MAX_KEPT, description="best transitions kept per span (0: all)")
    scheduler: str | None = Field(None, description="a dask.distributed scheduler, tcp://HOST:PORT; default: here")
    cache: str | None = Field(None, description="tile cache folder, relative to this file; default: by the output")

    @field_validator("scheduler")
    @classmethod
    def _scheduler_address(cls, v: str | None) -> str | None:
        problem = None if v is None else scheduler_problem(v)
        if problem is not None:
            raise ValueError(problem)
        return v

    @model_validator(mode="after")
    def _one_threshold(self) -> BuildParams:
        if self.threshold is not None and self.threshold_quantile is not None:
            raise ValueError("give either threshold or threshold_quantile, not both")
        return self

    def in_frames(self, fps: float) -> FrameParams:
        """The time parameters in frames at ``fps``: a frames key as given, else its seconds."""

        def frames(given: int | None, seconds: float, least: int) -> int:
            if given is not None:
                return given
            n = max(least, round(seconds * fps))
            if n > MAX_FRAMES:
                raise ConfigError(f"a time key gives {n:,} frames at {fps:g} fps, above the {MAX_FRAMES:,} allowed")
            return n

        window = frames(self.window, self.window_seconds, 2)
        gap_seconds = self.same_clip_gap_seconds
        return FrameParams(
            fps=fps,
            window=window,
            oms_segment=frames(self.oms_segment, self.oms_segment_seconds, 1),
            same_clip_gap=frames(self.same_clip_gap, gap_seconds, 1) if gap_seconds is not None else self.same_clip_gap,
            budget_span=max(1, round(self.budget_seconds * fps)),
        )


@dataclass(frozen=True)
class FrameParams:
    """The build's time parameters in frames at the project rate (converted once, at load)."""

    fps: float
    window: int
    oms_segment: int
    same_clip_gap: int | None  # None: the window
    budget_span: int  # frames whose outgoing transitions share one budget


class LayerConfig(_Strict):
    """A body part: the subtree of ``root`` less ``exclude``; ``weights`` per joint (default:
    ``Skeleton.figure_weights``, 1 but for helper joints and clusters such as fingers)."""

    name: str = Field(min_length=1)
    root: str = Field(min_length=1)
    exclude: tuple[str, ...] = ()
    weights: dict[str, float] = Field(default_factory=dict)
    threshold: float | None = Field(None, gt=0, le=MAX_DISTANCE, description="overrides build.threshold here")

    @field_validator("name")
    @classmethod
    def _name_is_a_word(cls, v: str) -> str:
        if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_\-.]*", v):
            raise ValueError("a layer name is one word of letters, digits, '-', '_' or '.'")
        return v

    @field_validator("weights")
    @classmethod
    def _weights_positive(cls, v: dict[str, float]) -> dict[str, float]:
        bad = [k for k, w in v.items() if not 0 <= w <= MAX_WEIGHT]
        if bad:
            joint = bad[0]
            raise ValueError(f"weights[{joint!r}] is {v[joint]}, outside the allowed range 0 <= weight <= {MAX_WEIGHT}")
        return v


class ClipConfig(_Strict):
    """One BVH file (or one ``animation`` of a glTF file), or the part of it from ``start`` to
    ``end`` seconds (a long take cut into named, tagged clips: several entries may share a file);
    its tags hold for the root layer, ``layer_tags`` for named layers."""

    file: str
    animation: str | None = None
    name: str | None = None
    start: float | None = Field(None, ge=0, le=MAX_TAKE_SECONDS, description="seconds into the file the clip starts")
    end: float | None = Field(None, gt=0, le=MAX_TAKE_SECONDS, description="seconds into the file the clip ends")
    tags: tuple[str, ...] = ()
    layer_tags: dict[str, tuple[str, ...]] = Field(default_factory=dict)
    exclude_layers: tuple[str, ...] = ()

    @model_validator(mode="after")
    def _start_before_end(self) -> ClipConfig:
        if self.start is not None and self.end is not None and self.start >= self.end:
            raise ValueError(f"start ({self.start:g} s) must come before end ({self.end:g} s)")
        return self


class TransitionRule(_Strict):
    """Manual marking (thesis): forbid, allow or re-threshold transitions between groups of clips.

    Patterns are clip names (shell-style wildcards allowed) or tags, matched case-insensitively.
    Once a layer has an ``allow`` rule, transitions between two different clips need one. A
    ``threshold`` rule sets the RMS threshold for its pairs (e.g. looser between walking and
    standing clips, which never come closer); such transitions still cost by the layer's own.
    """

    rule: Literal["forbid", "allow", "threshold"]
    threshold: float | None = Field(None, gt=0, le=MAX_DISTANCE)
    between: tuple[str, ...] = Field(min_length=1)
    and_: tuple[str, ...] = Field(alias="and", min_length=1)
    layers: tuple[str, ...] = ()
    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True, allow_inf_nan=False)


class TagGroup(_Strict):
    """A tag given to a group of clips on some layers (what `mlmg tags suggest` prints).

    ``clips`` are clip names (shell-style wildcards allowed, any case); the tag is added to the
    clips' tags on each layer named (default: every layer).
    """

    tag: str = Field(min_length=1)
    clips: tuple[str, ...] = Field(min_length=1)
    layers: tuple[str, ...] = ()


class ProjectConfig(_Strict):
    """The whole project file."""

    name: str = "mlmg-project"
    clip_dir: str = "."
    up: Literal["auto", "y", "z", "x", "-y", "-z", "-x"] = Field(
        "auto", description="the axis that is up in the clip files (auto: detected from the motion)"
    )
    build: BuildParams = BuildParams()
    layers: tuple[LayerConfig, ...] = Field(min_length=1)
    clips: tuple[ClipConfig, ...] = Field(min_length=1, max_length=MAX_CLIPS)
    transitions: tuple[TransitionRule, ...] = ()
    tag_groups: tuple[TagGroup, ...] = ()

    @model_validator(mode="after")
    def _names_known(self) -> ProjectConfig:
        layer_names = [layer.name for layer in self.layers]
        lowered = [n.lower() for n in layer_names]  # names are looked up without case (mlmg.names)
        for dup in {n for n, low in zip(layer_names, lowered, strict=True) if lowered.count(low) > 1}:
            raise ValueError(f"layer {dup!r} is defined twice")
        known = {n.lower() for n in layer_names}
        first_named: dict[str, int] = {}
        for i, name in enumerate(self.clip_names()):
            j = first_named.setdefault(name.lower(), i)
            if j != i:
                raise ValueError(f"clips[{i}] is named {name!r} like clips[{j}]: every clip needs its own name")
        for i, clip in enumerate(self.clips):
            for layer in list(clip.layer_tags) + list(clip.exclude_layers):
                if layer.lower() not in known:
                    raise ValueError(f"clips[{i}] names layer {layer!r}, which is not one of {', '.join(layer_names)}")
        for i, rule in enumerate(self.transitions):
            if (rule.rule == "threshold") != (rule.threshold is not None):
                raise ValueError(f"transitions[{i}]: a 'threshold' value goes with rule = 'threshold' only")
            for layer in rule.layers:
                if layer.lower() not in known:
                    raise ValueError(f"transitions[{i}] names unknown layer {layer!r}")
        for i, group in enumerate(self.tag_groups):
            for layer in group.layers:
                if layer.lower() not in known:
                    raise ValueError(f"tag_groups[{i}] names unknown layer {layer!r}")
        return self

    def clip_names(self) -> list[str]:
        """Each clip's name: given, else its glTF animation's, else the file's stem."""
        return [c.name or c.animation or Path(c.file).stem for c in self.clips]


_BOUND_ERRORS = frozenset({"greater_than", "greater_than_equal", "less_than", "less_than_equal", "finite_number"})


def _field_info(loc: tuple) -> FieldInfo | None:
    """The pydantic field a validation error's location names (through nested models and tuples)."""
    model: type[BaseModel] | None = ProjectConfig
    info = None
    for part in loc:
        if isinstance(part, int):
            continue
        fields = {f.alias or n: f for n, f in model.model_fields.items()} if model else {}
        info = fields.get(part)
        if info is None:
            return None
        model = next((t for t in _inner_types(info.annotation) if isinstance(t, type) and issubclass(t, BaseModel)),
                     None)
    return info


def _inner_types(annotation: object) -> list[object]:
    args = typing.get_args(annotation)
    return [annotation] if not args else [t for a in args for t in _inner_types(a)]


def _allowed_range(key: str, info: FieldInfo) -> str:
    """``0 < threshold <= 1e+06``: the field's bounds as one expression."""
    lo = hi = ""
    for bound in info.metadata:
        if isinstance(bound, annotated_types.Gt):
            lo = f"{bound.gt} < "
        elif isinstance(bound, annotated_types.Ge):
            lo = f"{bound.ge} <= "
        elif isinstance(bound, annotated_types.Lt):
            hi = f" < {bound.lt}"
        elif isinstance(bound, annotated_types.Le):
            hi = f" <= {bound.le}"
    return f"{lo}{key}{hi}"


def _describe(error: dict) -> str:
    where = ".".join(str(p) if not isinstance(p, int) else f"[{p}]" for p in error["loc"])
    where = where.replace(".[", "[")
    message = error["msg"].removeprefix("Value error, ")
    info = _field_info(error["loc"]) if error["type"] in _BOUND_ERRORS else None
    if info is not None:
        value = shortened(str(error["input"]))
        message = f"{value} is outside the allowed range {_allowed_range(str(error['loc'][-1]), info)}"
    elif error["type"] == "too_long":
        ctx = error.get("ctx", {})
        message = f"{ctx.get('actual_length', 0):,} entries, at most {ctx.get('max_length', 0):,} allowed"
    elif error["type"] == "extra_forbidden":
        message = "unknown key (check its spelling)"
    elif error["type"] == "missing":
        message = "required key is missing"
    return f"{where}: {message}" if where else message


def parse_config(text: str, path: str | Path = "<config>") -> ProjectConfig:
    """Validate TOML text as a project config."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        match = re.search(r"line (\d+)", str(exc))
        raise ConfigError(f"not valid TOML: {exc}", path, int(match.group(1)) if match else None) from None
    except RecursionError:
        raise ConfigError("not a config: tables or arrays nested too deep", path) from None
    try:
        config = ProjectConfig.model_validate(raw)
    except ValidationError as exc:
        problems = [_describe(e) for e in exc.errors()]
        more = f" (and {len(problems) - 1} more: {'; '.join(problems[1:4])})" if len(problems) > 1 else ""
        raise ConfigError(problems[0] + more, path) from None
    return config


def load_config(path: str | Path) -> ProjectConfig:
    """Read and validate a project config file."""
    path = Path(path)
    try:
        text = read_input(path, limit=MAX_CONFIG_BYTES, error=ConfigError, what="a config").decode("utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read the config: {exc.strerror}", path) from None
    except UnicodeDecodeError:
        raise ConfigError("the config is not UTF-8 text", path) from None
    return parse_config(text, path)


def clip_paths(config: ProjectConfig, config_path: str | Path) -> list[Path]:
    """The clips' files, relative to ``clip_dir`` which is relative to the config file."""
    base = Path(config_path).parent / config.clip_dir
    return [(base / c.file) for c in config.clips]


def matches(pattern: str, name: str, tags: tuple[str, ...]) -> bool:
    """A transition-rule pattern against a clip name (wildcards) or one of its tags."""
    p = pattern.lower()
    return fnmatch.fnmatchcase(name.lower(), p) or any(fnmatch.fnmatchcase(t.lower(), p) for t in tags)
