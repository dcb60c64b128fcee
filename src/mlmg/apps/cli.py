"""The `mlmg` command line. Errors a user can fix print one line and exit with status 2."""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.text import Text
from rich.tree import Tree

from mlmg._version import __version__
from mlmg.apps.console import console, err_console
from mlmg.apps.errors import OneLineTyper, user_errors
from mlmg.apps.viz.plot_app import plot_app
from mlmg.errors import MlmgError, OutputError, ScriptError
from mlmg.fileio import check_writable, read_input
from mlmg.names import plain

if TYPE_CHECKING:
    from mlmg.motion.skeleton import Skeleton

app = OneLineTyper(
    name="mlmg",
    help="Multi-layered motion graphs: build layered graphs from BVH clips, synthesize with Motion Script.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
app.add_typer(plot_app, name="plot", help="Pictures: distances, OMS tables, motion-level graphs, connectivity, feet.")
tags_app = typer.Typer(no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False)
app.add_typer(tags_app, name="tags", help="Tags found from the motion: groups of clips by OMS.")


MAX_RUN_SECONDS = 3600.0  # an hour of motion: longer runs are a typo more often than a wish
SeedOption = Annotated[
    int, typer.Option(min=0, max=2**63 - 1, help="Random seed, 0 or more (the start clip when --start is not given).")
]
ForceOption = Annotated[bool, typer.Option("--force", help="Replace an output file even if it is read-only.")]
SetOption = Annotated[
    list[str] | None,
    typer.Option("--set", metavar="KEY=VALUE", help="A run-time setting (mlmg.Settings), e.g. blending=inertialize or "
                 "fade_in_seconds=inf; repeat for more."),
]  # fmt: skip


def settings_from(pairs: list[str] | None):  # noqa: ANN201 - mlmg.Settings (imported late: fast --help)
    """The run-time settings ``--set`` gives (the defaults for none)."""
    from mlmg.runtime.controller import Settings

    return Settings().with_pairs(pairs or [])


def _version(value: bool) -> None:
    if value:
        console.print(f"mlmg {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version.")
    ] = False,
    max_input_mb: Annotated[
        float | None,
        typer.Option("--max-input-mb", min=1.0, max=1e7, help="Largest BVH or glTF file read, in MiB (default 1024)."),
    ] = None,
) -> None:
    """mlmg command line."""
    if max_input_mb is not None:
        from mlmg.motion import bvh

        bvh.MAX_BYTES = int(max_input_mb * 2**20)


@app.command()
@user_errors
def info(path: Annotated[Path, typer.Argument(help="A .bvh or .glb/.gltf clip, or a .mlmg graph.")]) -> None:
    """Describe a BVH or glTF clip (joints, channels, frames, guessed layers; a glTF file's animations) or a
    built graph."""
    if path.suffix.lower() == ".mlmg":
        from mlmg.apps.report import print_graph_info
        from mlmg.graph.store import load_graph

        print_graph_info(load_graph(path), console)
        return
    from mlmg.motion.axes import upright
    from mlmg.motion.clipfiles import is_gltf, load_clip_file
    from mlmg.motion.skeleton import guess_layers

    clips = load_clip_file(path)
    clip = clips[0] if is_gltf(path) else upright(clips[0])  # glTF is +Y up
    sk = clip.skeleton
    nodes = {}
    tree = Tree(Text(plain(path.name), style="bold"))
    for j, name in enumerate(sk.names):
        parent = tree if sk.parents[j] < 0 else nodes[int(sk.parents[j])]
        nodes[j] = parent.add(Text.assemble(plain(name), "  ", (describe_channels(sk.channels[j]), "dim")))
    console.print(tree)
    how_up = "glTF" if is_gltf(path) else "detected" if clip.n_frames > 1 else "assumed: one frame cannot tell"
    console.print(
        f"joints {sk.n_joints}, channels {sk.n_channels}, frames {clip.n_frames}, "
        f"fps {clip.fps:.3f}, duration {clip.duration:.2f} s, "
        f"{sk.up.upper()} up ({how_up})"
    )
    if is_gltf(path):
        console.print(f"{len(clips)} animations (each a clip): " + ", ".join(
            f"{plain(c.name)} ({c.n_frames} frames at {c.fps:g} fps)" for c in clips), highlight=False)
    layers = guess_layers(sk, clip.positions()[0])
    console.print("layers mlmg init would guess: " + ", ".join(f"{n} ({plain(r)})" for n, r in layers))
    for line in figure_notes(sk):
        console.print(line, highlight=False)


def figure_notes(sk: Skeleton) -> list[str]:
    """What mlmg reads off a skeleton besides its layers: the legs (foot contacts and locking need
    them), helper joints beside the figure, and clusters of small joints sharing one weight."""
    import numpy as np

    from mlmg.motion.feet import find_legs

    names = [plain(n) for n in sk.names]  # from a file: nothing a terminal would act on
    legs = find_legs(sk)
    notes = [f"legs: {', '.join(f'{names[leg.hip]} .. {names[leg.toe]}' for leg in legs)}" if legs else
             "no legs found: no foot contacts, no foot locking, no skating figures"]  # fmt: skip
    weights = sk.figure_weights
    helpers = [names[j] for j in range(sk.n_joints) if weights[j] == 0.0]
    if helpers:
        notes.append(f"{len(helpers)} helper joints beside the figure weigh 0 and are not drawn; they move with "
                     f"it, and one that copies a joint stays on it: {', '.join(helpers)}")  # fmt: skip
    shared: dict[int, int] = {}
    for j in np.flatnonzero((weights > 0.0) & (weights < 1.0)):
        top = int(j)
        while 0.0 < weights[sk.parents[top]] < 1.0:
            top = int(sk.parents[top])
        shared[int(sk.parents[top])] = shared.get(int(sk.parents[top]), 0) + 1
    if shared:
        notes.append("joints sharing one weight (fingers, toes): "
                     + ", ".join(f"{n} under {names[j]}" for j, n in shared.items()))  # fmt: skip
    return notes


@app.command()
@user_errors
def init(
    folder: Annotated[Path | None, typer.Argument(help="Folder of .bvh, .glb or .gltf files.")] = None,
    output: Annotated[str, typer.Option("-o", "--output", help="Config file to write.")] = "project.toml",
    force: Annotated[bool, typer.Option(help="Replace an existing config.")] = False,
    example: Annotated[
        Path | None, typer.Option("--example", metavar="DIR", help="Copy the sample project here to edit instead.")
    ] = None,
) -> None:
    """Write a starting project config from a folder of BVH or glTF files (one per skeleton found), or copy
    out the sample project."""
    from mlmg.motion.resample import same_rate
    from mlmg.project.init import write_default_config

    if (folder is None) == (example is None):
        raise MlmgError("give a folder of .bvh, .glb or .gltf files, or --example DIR to copy the sample project")
    if example is not None:
        from mlmg.project.sample import copy_sample

        config_path = copy_sample(example)
        console.print(f"copied the sample project to {example}: build it with `mlmg build {config_path}`")
        return

    from mlmg.motion.clipfiles import clip_files, convertible_files

    target = check_writable(output, force=force, inputs=clip_files(folder))
    written = write_default_config(folder, target, overwrite=force)
    if len(written) > 1:
        console.print(f"{folder} holds clips of {len(written)} skeletons; one graph needs one, so one config each:")
    for path, config, group in written:
        layers = plain(", ".join(f"{x['name']} ({x['root']})" for x in config["layers"]))
        console.print(
            f"wrote {path}: {len(config['clips'])} clips at {config['build']['fps']:g} fps, "
            f"{config['up'].upper()} up; layers {layers}",
            highlight=False,
        )
        if len(written) > 1:
            console.print(f"  {plain(group.describe())}", highlight=False)
        for line in figure_notes(group.clips[0].skeleton):
            console.print(f"  {line}", highlight=False)
        resampled = [c.fps for c in group.clips if not same_rate(c.fps, config["build"]["fps"])]
        if resampled:
            rates = ", ".join(f"{r:g}" for r in sorted({round(r, 3) for r in resampled}))
            console.print(f"  {len(resampled)} clips at {rates} fps are resampled to "
                          f"{config['build']['fps']:g} fps (the rate with the largest share of the clips' time); set "
                          "[build] fps to build at another", highlight=False)  # fmt: skip
        if group.too_short:
            names = plain(", ".join(f.name for f in group.too_short))
            console.print(f"  left out {len(group.too_short)} clips shorter than a window and a frame: {names}",
                          highlight=False)  # fmt: skip
    others = convertible_files(folder)
    if others:
        names = plain(", ".join(f.name for f in others[:3]) + (" ..." if len(others) > 3 else ""))
        console.print(f"left out what mlmg does not read ({names}): `mlmg convert` turns it into BVH",
                      highlight=False)  # fmt: skip


@app.command()
@user_errors
def convert(
    files: Annotated[list[Path], typer.Argument(help="FBX files (or .dae, .glb, .gltf, .abc, .usd).")],
    output: Annotated[Path, typer.Option("-o", "--output", help="Folder to write the BVH files to.")],
    blender: Annotated[
        str | None, typer.Option(help="The Blender to run (default: $MLMG_BLENDER, else blender on the PATH).")
    ] = None,
    force: Annotated[bool, typer.Option(help="Replace BVH files already in the folder.")] = False,
    fps: Annotated[
        float, typer.Option(help="Frame rate for files that carry none (glTF, Collada); FBX says its own.")
    ] = 30.0,
) -> None:
    """Turn FBX (and anything Blender imports) into BVH clips, by running Blender in the background:
    one BVH per file, or per take of a file that holds several."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from mlmg.apps.convert import convert as run_convert

    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=console, transient=False) as bar:
        task = bar.add_task("Blender converting", total=len(files))
        written = run_convert(files, output, blender=blender, force=force, fps=fps,
                              done=lambda _: bar.advance(task))
    console.print(f"wrote {len(written)} BVH files to {plain(str(output))}: make a project of them with "
                  f"`mlmg init {plain(str(output))} -o project.toml`", highlight=False)


@app.command()
@user_errors
def build(
    config: Annotated[Path, typer.Argument(help="Project config (TOML).")],
    output: Annotated[str, typer.Option("-o", "--output", help="Graph file to write.")] = "graph.mlmg",
    scheduler: Annotated[
        str | None, typer.Option(help="Run the distance tiles on this dask.distributed scheduler (tcp://HOST:PORT).")
    ] = None,
    workers: Annotated[
        int | None, typer.Option(help="Run the tiles on a local Dask cluster of this many worker processes.")
    ] = None,
    cache: Annotated[
        Path | None, typer.Option(help="Folder of finished tiles (default: build.cache, else .mlmg-cache by -o).")
    ] = None,
    no_cache: Annotated[bool, typer.Option("--no-cache", help="Keep no tiles (a stopped build starts over).")] = False,
    force: ForceOption = False,
) -> None:
    """Build the multi-layered motion graph of a project and save it as one .mlmg file.

    Finished tiles are cached: a stopped build resumes, an edited clip recomputes only its tiles."""
    from mlmg.construct.executors import check_executor

    if config.is_dir():
        raise MlmgError(f"{config} is a folder, and a build reads a project config: write one with "
                        f"`mlmg init {config} -o project.toml`, then `mlmg build project.toml`")  # fmt: skip
    check_executor(scheduler, workers)
    target = check_writable(output, force=force, inputs=[config])
    graph = build_graph_file(config, target, scheduler=scheduler, workers=workers, cache=cache,
                             use_cache=not no_cache, force=force)  # fmt: skip
    from mlmg.apps.report import print_graph_info

    print_graph_info(graph, console)


def build_graph_file(  # noqa: ANN201 - MultiLayerGraph, imported lazily
    config: Path,
    output: Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    cache: Path | None = None,
    use_cache: bool = True,
    force: bool = False,
):
    """Load, build with progress for the whole build and per layer, save; shared by `build` and `demo`.
    The output may be none of the clip files either (checked once the config names them)."""
    import contextlib
    import time

    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TaskProgressColumn,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from mlmg.construct.distance.cache import TileCache
    from mlmg.construct.executors import make_executor
    from mlmg.construct.layers import build_multilayer
    from mlmg.construct.plan import tile_counts
    from mlmg.construct.profile import Profile
    from mlmg.graph.store import save_graph
    from mlmg.project import load_project
    from mlmg.project.config import clip_paths

    t0 = time.perf_counter()
    profile = Profile.started()
    with console.status(f"loading {config}"):
        project = load_project(config)
    profile.lap("load clips")
    check_writable(output, force=force, inputs=[config, *clip_paths(project.config, config)])
    params = project.config.build
    tiles = None
    if use_cache:
        folder = cache or (config.parent / params.cache if params.cache else output.parent / ".mlmg-cache")
        tiles = TileCache(folder)
    totals = tile_counts(project)
    executor = make_executor(scheduler or params.scheduler, workers)
    columns = (
        TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TaskProgressColumn(),
        TextColumn("{task.fields[rate]}"), TimeElapsedColumn(), TimeRemainingColumn(),
    )
    with contextlib.closing(executor), Progress(*columns, console=console, transient=False) as bar:
        console.print(f"distance tiles run on {executor.name}" + (f"; cache {tiles.folder}" if tiles else ""))
        whole = bar.add_task("all layers", total=sum(totals.values()), rate="")
        tasks: dict[str, int] = {}
        done_by_layer: dict[str, int] = {}
        start = time.perf_counter()

        def progress(layer: str, done: int, total: int) -> None:
            if layer not in tasks:  # a bar per layer, started when the layer starts: honest times
                tasks[layer] = bar.add_task(f"  {layer}", total=total, rate="")
            done_by_layer[layer] = done
            bar.update(tasks[layer], completed=done, total=total)
            finished = sum(done_by_layer.values())
            rate = finished / max(time.perf_counter() - start, 1e-9)
            bar.update(whole, completed=finished, rate=f"{rate:.1f} tiles/s")

        try:
            graph = build_multilayer(project, progress, executor=executor, cache=tiles, profile=profile)
        except KeyboardInterrupt:
            done = (
                f"{tiles.writes + tiles.hits} finished tiles are in {tiles.folder}: the same command resumes"
                if tiles else "no tile cache, so a new build starts over"
            )
            err_console.print(f"build stopped; {done}", highlight=False)
            raise typer.Exit(130) from None
    t1 = time.perf_counter()

    def saved() -> dict:
        profile.lap("save")
        profile.close()
        return profile.to_json()

    size = save_graph(graph, output, profile=saved)
    graph.build_info["seconds"] = t1 - t0
    reused = f", {tiles.hits} of {sum(totals.values())} tiles from the cache" if tiles and tiles.hits else ""
    console.print(f"wrote {output} ({size / 1e6:.1f} MB) in {time.perf_counter() - t0:.1f} s{reused}")
    return graph


@tags_app.command("suggest")
@user_errors
def tags_suggest(
    graph_path: Annotated[Path, typer.Argument(metavar="GRAPH", help="A .mlmg graph.")],
    layer: Annotated[str, typer.Option("--layer", "-l", help="Layer whose clips to group.")],
    groups: Annotated[int | None, typer.Option(help="Number of groups; default: the best by silhouette.")] = None,
) -> None:
    """Group a layer's clips by OMS and print a tag per group, as TOML to paste into the config."""
    from mlmg.apps.tags import as_toml, suggest_groups
    from mlmg.graph.store import load_graph

    graph = load_graph(graph_path)
    print(as_toml(graph, layer, suggest_groups(graph, layer, groups)), end="")


@app.command()
@user_errors
def run(
    graph_path: Annotated[Path, typer.Argument(metavar="GRAPH", help="A .mlmg graph.")],
    script: Annotated[Path | None, typer.Argument(help="A Motion Script file (one command per line).")] = None,
    command: Annotated[list[str] | None, typer.Option("-c", "--do", help="A command; repeat for more.")] = None,
    seconds: Annotated[
        float | None, typer.Option(help=f"Length of the output, up to {MAX_RUN_SECONDS:g} s; default: until done.")
    ] = None,
    output: Annotated[
        str, typer.Option("-o", "--output", help="File to write: .bvh, or .glb/.gltf (glTF 2.0 with a stick figure).")
    ] = "out.bvh",
    seed: SeedOption = 0,
    start: Annotated[str | None, typer.Option(help="Clip to start in.")] = None,
    force: ForceOption = False,
    scale: Annotated[
        float, typer.Option(help="glTF only: metres per skeleton unit (0.01 for centimetres); glTF means metres.")
    ] = 1.0,
    setting: SetOption = None,
) -> None:
    """Synthesize motion from Motion Script and write BVH or glTF plus NAME.events.json."""
    from mlmg.apps.synthesis import events_path_of, run_script, write_run
    from mlmg.graph.store import load_graph
    from mlmg.motion.gltf import check_scale
    from mlmg.script import parse_script

    if script is None and not command:
        raise MlmgError("give a script file or at least one -c/--do command")
    settings = settings_from(setting)
    if seconds is not None and not (math.isfinite(seconds) and 0 < seconds <= MAX_RUN_SECONDS):
        raise MlmgError(f"--seconds must be a number of seconds above 0 and at most {MAX_RUN_SECONDS:g}, not {seconds}")
    check_scale(scale)
    inputs = [graph_path, *([script] if script else [])]
    target = check_writable(output, force=force, inputs=inputs)
    check_writable(events_path_of(target), force=force, inputs=inputs)
    lines = [] if script is None else [read_script(script)]
    lines += command or []
    parsed = parse_script("\n".join(lines), source=str(script) if script and not command else None)
    graph = load_graph(graph_path)
    with console.status("synthesizing"):
        result = run_script(graph, parsed, seconds=seconds, seed=seed, start=start, settings=settings)
    print_explanations(result.explanations)
    events_path = write_run(result, target, gltf_scale=scale)
    print_run_summary(result, target, events_path, graph.fps)


@app.command()
@user_errors
def explain(
    graph_path: Annotated[Path, typer.Argument(metavar="GRAPH", help="A .mlmg graph.")],
    command: Annotated[str, typer.Argument(help="A Motion Script command, e.g. 'WALK and BYE'.")],
    setting: SetOption = None,
) -> None:
    """Show which graph and clips each term of a command goes to, and why, and where its goal takes the root
    (path files are read from the current folder; --set units=cm names the files' length unit)."""
    from mlmg.graph.store import load_graph
    from mlmg.script import parse_command
    from mlmg.script.resolver import Resolver

    units = settings_from(setting).units or None
    graph = load_graph(graph_path)
    resolver = Resolver(graph, units=units, folder=Path("."))
    console.print(resolver.resolve(parse_command(command)).explain(graph), highlight=False)


@app.command()
@user_errors
def repl(
    graph_path: Annotated[Path, typer.Argument(metavar="GRAPH", help="A .mlmg graph.")],
    seed: SeedOption = 0,
    start: Annotated[str | None, typer.Option(help="Clip to start in.")] = None,
    setting: SetOption = None,
) -> None:
    """Type Motion Script at a live character (prompt Motion Script>>>, history, tab completion, :save)."""
    from mlmg.apps.repl import run_repl

    run_repl(graph_path, seed=seed, start=start, settings=settings_from(setting))


@app.command()
@user_errors
def serve(
    graph_path: Annotated[Path, typer.Argument(metavar="GRAPH", help="A .mlmg graph.")],
    host: Annotated[str, typer.Option(help="Address to bind (loopback unless told otherwise).")] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="Port.")] = 8000,
    open_browser: Annotated[bool, typer.Option("--open", help="Open the page in a browser.")] = False,
    setting: SetOption = None,
) -> None:
    """The interactive viewer: one live controller per browser tab, a button row per layer."""
    from mlmg.apps.server.launch import serve as serve_graph

    serve_graph(graph_path, host=host, port=port, open_browser=open_browser, settings=settings_from(setting))


@app.command()
@user_errors
def view(
    bvh_path: Annotated[Path, typer.Argument(metavar="BVH", help="A BVH file.")],
    host: Annotated[str, typer.Option(help="Address to bind.")] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="Port.")] = 8000,
    open_browser: Annotated[bool, typer.Option("--open", help="Open the page in a browser.")] = False,
) -> None:
    """Any BVH file in the same viewer, played in a loop."""
    from mlmg.apps.server.launch import view as view_bvh

    view_bvh(bvh_path, host=host, port=port, open_browser=open_browser)


@app.command()
@user_errors
def demo(
    config: Annotated[Path | None, typer.Argument(help="Project config; default: the bundled sample.")] = None,
    out: Annotated[Path, typer.Option(help="Folder for the demo's outputs.")] = Path("out"),
    script: Annotated[Path | None, typer.Option(help="Motion Script to run; default: the sample's.")] = None,
    serve_viewer: Annotated[bool, typer.Option("--serve/--no-serve", help="Serve the viewer at the end.")] = True,
    host: Annotated[str, typer.Option(help="Viewer address.")] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="Viewer port.")] = 8000,
) -> None:
    """The main job: build the graph, run a Motion Script, write BVH, serve the viewer."""
    from mlmg.apps.report import print_project_summary
    from mlmg.apps.synthesis import events_path_of, run_script, write_run
    from mlmg.project import load_project
    from mlmg.project.sample import sample_config, sample_script
    from mlmg.script import parse_script

    config = config or sample_config()
    script = script or sample_script()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot make the output folder: {exc.strerror}", out) from None
    bvh = out / f"{script.stem}.bvh"
    for path in (bvh, events_path_of(bvh)):  # before the build: the graph's own name is checked in it
        check_writable(path, inputs=[config, script])
    print_project_summary(load_project(config), console)
    graph_path = out / f"{config.stem}.mlmg"
    graph = build_graph_file(config, graph_path, use_cache=False)  # the sample builds in seconds: no tile cache
    text = read_script(script)
    with console.status(f"running {script}"):
        result = run_script(graph, parse_script(text, source=str(script)), seed=0)
    events = write_run(result, bvh)
    print_run_summary(result, bvh, events, graph.fps)
    if serve_viewer:
        from mlmg.apps.server.launch import serve

        serve(graph_path, host=host, port=port, open_browser=False)


def print_run_summary(result, bvh: Path, events: Path, fps: float) -> None:  # noqa: ANN001 - RunResult
    """What a synthesis run wrote and how good it is (lengths to 3 significant figures, so a
    library in metres reads as well as one in centimetres)."""
    m = result.metrics
    blends = Counter(e["event"] for e in result.events if e["event"] in ("fade-in", "forced-blend"))
    fallbacks = (
        f"; blend-ins {blends['fade-in']} (a part whose graph had no quick way to its target), "
        f"forced blends back {blends['forced-blend']} (a part that could not meet its parent)"
        if blends else ""
    )
    console.print(
        f"wrote {bvh} ({m.frames} frames, {m.frames / fps:.1f} s) and {events}\n"
        f"transitions {m.transitions}: RMS error mean {m.transition_rms_mean:.3g}, "
        f"max {m.transition_rms_max:.3g}; foot skating {m.foot_skating_ratio:.1%} "
        f"({', '.join(f'{k} {v:.1%}' for k, v in m.foot_skating_per_foot.items())}; "
        f"{m.skating_in_blends:.0%} of it inside blends; the clips it played: {result.source_foot_skating:.1%}); "
        f"loops repeated {m.loop_repeat_share:.0%}; "
        f"velocity jump at blend boundaries {m.velocity_jump_boundary:.3g} vs {m.velocity_jump_elsewhere:.3g} "
        f"elsewhere, inside blends {m.velocity_jump_in_blends:.3g} vs {m.velocity_jump_around_blends:.3g} "
        f"beside them (skeleton units/s){fallbacks}",
        highlight=False,
    )
    for refusal in result.refusals:
        err_console.print(Text("refused: ", style="yellow") + Text(plain(refusal)), highlight=False)
    if result.cut_short:
        err_console.print(Text("warning: ", style="yellow") + Text(plain(result.cut_short)), highlight=False)


MAX_EXPLAINED = 12  # distinct commands explained before a run; a long script's others are counted


def print_explanations(explanations: list[str]) -> None:
    """How each distinct command of a run was resolved (one text each): the first ``MAX_EXPLAINED``,
    then how many more."""
    for text in explanations[:MAX_EXPLAINED]:
        console.print(text, highlight=False)
    if len(explanations) > MAX_EXPLAINED:
        console.print(f"and {len(explanations) - MAX_EXPLAINED:,} more distinct commands (`mlmg explain GRAPH COMMAND` "
                      "explains one)", highlight=False)  # fmt: skip


def read_script(path: Path) -> str:
    """A Motion Script file's text, or an error naming the file (and the line of a bad byte)."""
    from mlmg.script.parser import MAX_SCRIPT_CHARS

    try:
        data = read_input(path, limit=4 * MAX_SCRIPT_CHARS, error=ScriptError, what="a Motion Script")
    except OSError as exc:
        raise MlmgError(f"{path}: cannot read the script: {exc.strerror}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise MlmgError(f"{path}:{line}: the script is not UTF-8 text (byte {exc.start})") from None


def describe_channels(channels: tuple[str, ...]) -> str:
    """A short form of a joint's channel list, e.g. ``6 ch: pos XYZ, rot ZXY``."""
    pos = "".join(c[0] for c in channels if c.endswith("position"))
    rot = "".join(c[0] for c in channels if c.endswith("rotation"))
    parts = ([f"pos {pos}"] if pos else []) + ([f"rot {rot}"] if rot else [])
    return f"{len(channels)} ch: {', '.join(parts) or 'none'}"
