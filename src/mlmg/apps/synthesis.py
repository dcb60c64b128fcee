"""One synthesis run end to end: Motion Script in, BVH, an event log and metrics out."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mlmg.apps.timeline import events_document
from mlmg.fileio import atomic_write_files
from mlmg.graph.multilayer import MultiLayerGraph
from mlmg.motion.bvh import format_bvh
from mlmg.motion.clip import Clip
from mlmg.motion.gltf import GLTF_SUFFIXES, format_gltf
from mlmg.runtime.controller import Controller, Settings
from mlmg.runtime.metrics import Metrics, evaluate, source_foot_skating
from mlmg.script.ast import Script
from mlmg.script.resolver import Resolution
from mlmg.script.runner import ScriptRunner


@dataclass
class RunResult:
    clip: Clip
    events: list[dict]
    metrics: Metrics
    refusals: list[str]  # requests the controller refused, one line each
    cut_short: str | None  # what the run's time limit left unplayed, if anything
    explanations: list[str]  # one per distinct command
    source_foot_skating: float
    layers: list[tuple[str, int]]  # (name, parent index): the timeline's lanes

    @property
    def problems(self) -> list[str]:
        """Every refusal, and what was left unplayed: the events file's ``problems``."""
        return self.refusals + ([self.cut_short] if self.cut_short else [])


def run_script(
    graph: MultiLayerGraph,
    script: Script,
    *,
    seconds: float | None = None,
    tail_seconds: float = 2.0,
    seed: int = 0,
    start: str | None = None,
    settings: Settings | None = None,
) -> RunResult:
    """Play a script (every line resolved first) and measure what played.

    ``seconds`` fixes the length of the output (the script is cut or the last command held);
    without it the run lasts until the last command is done, then ``tail_seconds`` more.
    """
    controller = Controller(graph, start=start, seed=seed, settings=settings)
    runner = ScriptRunner(controller)
    resolutions = runner.resolve_script(script)
    if seconds is None:
        runner.run(resolutions, tail_seconds=tail_seconds)
    else:
        runner.enqueue(resolutions)
        for _ in range(int(round(seconds * graph.fps))):
            runner.step()
    rotations = np.stack(runner.rotations)
    translations = np.stack(runner.translations)
    return played(graph, runner, rotations, translations, _explanations(graph, resolutions))


def played(
    graph: MultiLayerGraph,
    runner: ScriptRunner,
    rotations: np.ndarray,
    translations: np.ndarray,
    explanations: list[str],
    *,
    first_frame: int = 0,
) -> RunResult:
    """What ``runner``'s controller played, measured: the output frames from ``first_frame`` on
    (``rotations``, ``translations``; a REPL's recording keeps only its newest), with the
    transitions, blends and events that fall in them, their times from the first of them."""
    controller = runner.controller
    n = rotations.shape[0]
    kept = [start >= first_frame for start, _, _ in controller.taken]
    start_time = first_frame / graph.fps
    events = [e.as_dict() for e in controller.events if e.time >= start_time - 1e-9]
    for e in events:
        e["time"] = round(e["time"] - start_time, 4)  # as the log rounds them
    metrics = evaluate(
        graph.skeleton,
        rotations,
        translations,
        graph.fps,
        [rms for rms, keep in zip(controller.transition_rms(), kept, strict=True) if keep],
        [f - first_frame for f in controller.blend_boundaries() if f >= first_frame],
        controller.blend_mask(first_frame + n)[first_frame:],
        [(li, e) for (_, li, e), keep in zip(controller.taken, kept, strict=True) if keep],
    )
    return RunResult(
        clip=Clip(graph.skeleton, rotations, translations, fps=graph.fps, name="synthesized"),
        events=events,
        metrics=metrics,
        refusals=[str(r) for r in runner.refusals],
        cut_short=runner.cut_short,
        explanations=explanations,
        source_foot_skating=source_foot_skating(graph.skeleton, graph.clips, controller.frames_played),
        layers=[(lg.name, lg.parent) for lg in graph.layers],
    )


def _explanations(graph: MultiLayerGraph, resolutions: list[Resolution]) -> list[str]:
    """How each distinct command was resolved, in script order (a command written again resolves the same)."""
    explained: dict[tuple[str, int], str] = {}
    for r in resolutions:
        key = (r.command.source_text, r.command.column)
        if key not in explained:
            explained[key] = r.explain(graph)
    return list(explained.values())


def events_path_of(path: Path) -> Path:
    """Where a run's event log goes beside its motion file ``path``: ``NAME.events.json``."""
    return path.with_suffix(".events.json")


def write_run(result: RunResult, path: str | Path, *, gltf_scale: float = 1.0) -> Path:
    """Write the motion (BVH, or glTF for a ``.glb``/``.gltf`` path, lengths times ``gltf_scale``)
    and, beside it, ``NAME.events.json``, as a pair (both or neither); returns the events path."""
    path = Path(path)
    events_path = events_path_of(path)
    clip = result.clip
    payload = events_document(
        result.layers, clip.fps, clip.n_frames / clip.fps, result.events,
        metrics=result.metrics.as_dict(),
        source_foot_skating_ratio=round(result.source_foot_skating, 4),
        problems=result.problems,
    )  # fmt: skip
    events = json.dumps(payload, indent=1).encode("utf-8")
    suffix = path.suffix.lower()
    if suffix in GLTF_SUFFIXES:
        motion = format_gltf(result.clip, binary=suffix == ".glb", scale=gltf_scale)
    else:
        motion = format_bvh(result.clip).encode("utf-8")
    atomic_write_files({path: motion, events_path: events})
    return events_path
