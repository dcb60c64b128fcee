"""The project config (TOML): clips, layers, transition rules and build parameters.

Validation is pydantic's; errors are re-worded to name the file, the key path and what was
expected, because a user edits this file by hand.
"""

from __future__ import annotations

import fnmatch
import re
import tomllib
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from mlmg.errors import ConfigError


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class BuildParams(_Strict):
    """How transitions are found; thresholds are RMS point errors in the skeleton's units."""

    window: int = Field(10, ge=2, description="frames compared (and blended) at a transition")
    threshold: float | None = Field(None, gt=0, description="largest RMS point error of a transition")
    threshold_quantile: float | None = Field(None, gt=0, lt=1, description="or: this quantile of all local minima")
    oms_segment: int = Field(10, ge=1, description="segment length s of the OMS table, in frames")
    tile: int = Field(2048, ge=64, description="windows per side of one distance tile")
    same_clip_gap: int | None = Field(None, ge=1, description="frames; default: the window")
    # scale: the transition budget, where tiles run, where finished ones are kept
    transitions_per_clip: int = Field(2, ge=0, description="best transitions kept per frame and target clip (0: all)")
    transitions_per_frame: int = Field(16, ge=0, description="best transitions kept per frame in all (0: all)")
    scheduler: str | None = Field(None, description="a dask.distributed scheduler, tcp://HOST:PORT; default: here")
    cache: str | None = Field(None, description="tile cache folder, relative to this file; default: by the output")

    @model_validator(mode="after")
    def _one_threshold(self) -> BuildParams:
        if self.threshold is not None and self.threshold_quantile is not None:
            raise ValueError("give either threshold or threshold_quantile, not both")
        return self


class LayerConfig(_Strict):
    """A body part: the subtree of ``root`` less ``exclude``; ``weights`` per joint (default 1)."""

    name: str = Field(min_length=1)
    root: str = Field(min_length=1)
    exclude: tuple[str, ...] = ()
    weights: dict[str, float] = Field(default_factory=dict)
    threshold: float | None = Field(None, gt=0, description="overrides build.threshold here")

    @field_validator("name")
    @classmethod
    def _name_is_a_word(cls, v: str) -> str:
        if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_\-.]*", v):
            raise ValueError("a layer name is one word of letters, digits, '-', '_' or '.'")
        return v

    @field_validator("weights")
    @classmethod
    def _weights_positive(cls, v: dict[str, float]) -> dict[str, float]:
        bad = [k for k, w in v.items() if w < 0]
        if bad:
            raise ValueError(f"weights must be >= 0 (joint {bad[0]!r})")
        return v


class ClipConfig(_Strict):
    """One BVH file; its tags hold for the root layer, ``layer_tags`` for named layers."""

    file: str
    name: str | None = None
    tags: tuple[str, ...] = ()
    layer_tags: dict[str, tuple[str, ...]] = Field(default_factory=dict)
    exclude_layers: tuple[str, ...] = ()


class TransitionRule(_Strict):
    """Manual marking (thesis): forbid, allow or re-threshold transitions between groups of clips.

    Patterns are clip names (shell-style wildcards allowed) or tags, matched case-insensitively.
    Once a layer has an ``allow`` rule, transitions between two different clips need one. A
    ``threshold`` rule sets the RMS threshold for its pairs (e.g. looser between walking and
    standing clips, which never come closer); such transitions still cost by the layer's own.
    """

    rule: Literal["forbid", "allow", "threshold"]
    threshold: float | None = Field(None, gt=0)
    between: tuple[str, ...] = Field(min_length=1)
    and_: tuple[str, ...] = Field(alias="and", min_length=1)
    layers: tuple[str, ...] = ()
    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)


class ProjectConfig(_Strict):
    """The whole project file."""

    name: str = "mlmg-project"
    clip_dir: str = "."
    build: BuildParams = BuildParams()
    layers: tuple[LayerConfig, ...] = Field(min_length=1)
    clips: tuple[ClipConfig, ...] = Field(min_length=1)
    transitions: tuple[TransitionRule, ...] = ()

    @model_validator(mode="after")
    def _names_known(self) -> ProjectConfig:
        layer_names = [layer.name for layer in self.layers]
        for dup in {n for n in layer_names if layer_names.count(n) > 1}:
            raise ValueError(f"layer {dup!r} is defined twice")
        known = {n.lower() for n in layer_names}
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
        return self

    def clip_names(self) -> list[str]:
        """Each clip's name: given, or the file's stem."""
        return [c.name or Path(c.file).stem for c in self.clips]


def _describe(error: dict) -> str:
    where = ".".join(str(p) if not isinstance(p, int) else f"[{p}]" for p in error["loc"])
    where = where.replace(".[", "[")
    message = error["msg"].removeprefix("Value error, ")
    if error["type"] == "extra_forbidden":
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
    try:
        config = ProjectConfig.model_validate(raw)
    except ValidationError as exc:
        problems = [_describe(e) for e in exc.errors()]
        more = f" (and {len(problems) - 1} more: {'; '.join(problems[1:4])})" if len(problems) > 1 else ""
        raise ConfigError(problems[0] + more, path) from None
    names = config.clip_names()
    for dup in sorted({n for n in names if names.count(n) > 1}):
        raise ConfigError(f"two clips are named {dup!r}; give one a distinct 'name'", path)
    return config


def load_config(path: str | Path) -> ProjectConfig:
    """Read and validate a project config file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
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
