"""The `mlmg` command line. Errors a user can fix print one line and exit with status 2."""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, TypeVar

import typer
from rich.console import Console
from rich.tree import Tree

from mlmg import __version__
from mlmg.errors import MlmgError

app = typer.Typer(
    name="mlmg",
    help="Multi-layered motion graphs: build layered graphs from BVH clips, synthesize with Motion Script.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
console = Console()
err_console = Console(stderr=True)
F = TypeVar("F", bound=Callable[..., object])


def user_errors(func: F) -> F:
    """Turn an MlmgError into a one-line message and exit status 2, never a traceback."""

    @functools.wraps(func)
    def wrapper(*args: object, **kwargs: object) -> object:
        try:
            return func(*args, **kwargs)
        except MlmgError as exc:
            err_console.print(f"[bold red]error:[/] {exc}", highlight=False, markup=True, soft_wrap=True)
            raise typer.Exit(2) from None

    return wrapper  # type: ignore[return-value]


def _version(value: bool) -> None:
    if value:
        console.print(f"mlmg {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version.")
    ] = False,
) -> None:
    """mlmg command line."""


@app.command()
@user_errors
def info(path: Annotated[Path, typer.Argument(help="A .bvh clip or a .mlmg graph.")]) -> None:
    """Describe a BVH clip (joints, channels, frames, guessed layers) or a built graph."""
    if path.suffix.lower() == ".mlmg":
        raise MlmgError(f"{path}: graph files come with `mlmg build` (not built yet in this version)")
    from mlmg.bvh import load_bvh
    from mlmg.skeleton import guess_layers

    clip = load_bvh(path)
    sk = clip.skeleton
    nodes = {}
    tree = Tree(f"[bold]{path.name}[/]")
    for j, name in enumerate(sk.names):
        parent = tree if sk.parents[j] < 0 else nodes[int(sk.parents[j])]
        nodes[j] = parent.add(f"{name}  [dim]{describe_channels(sk.channels[j])}[/]")
    console.print(tree)
    console.print(
        f"joints {sk.n_joints}, channels {sk.n_channels}, frames {clip.n_frames}, "
        f"fps {clip.fps:.3f}, duration {clip.duration:.2f} s"
    )
    layers = guess_layers(sk, clip.positions()[0])
    console.print("layers mlmg init would guess: " + ", ".join(f"{n} ({r})" for n, r in layers))


@app.command()
@user_errors
def init(
    folder: Annotated[Path, typer.Argument(help="Folder of .bvh files.")],
    output: Annotated[Path, typer.Option("-o", "--output", help="Config file to write.")] = Path(
        "project.toml"
    ),
    force: Annotated[bool, typer.Option(help="Replace an existing config.")] = False,
) -> None:
    """Write a starting project config from a folder of BVH files."""
    from mlmg.scaffold import write_default_config

    config = write_default_config(folder, output, overwrite=force)
    layers = ", ".join(f"{x['name']} ({x['root']})" for x in config["layers"])
    console.print(f"wrote {output}: {len(config['clips'])} clips; layers {layers}")


@app.command()
@user_errors
def demo(
    config: Annotated[Path, typer.Argument(help="Project config.")] = Path("examples/bandai.toml"),
    out: Annotated[Path, typer.Option(help="Folder for the demo's outputs.")] = Path("out"),
) -> None:
    """The main job on a project: load and summarize it (graph, synthesis and viewer follow)."""
    from mlmg.project import load_project
    from mlmg.report import print_project_summary

    project = load_project(config)
    print_project_summary(project, console)


def describe_channels(channels: tuple[str, ...]) -> str:
    """A short form of a joint's channel list, e.g. ``6 ch: pos XYZ, rot ZXY``."""
    pos = "".join(c[0] for c in channels if c.endswith("position"))
    rot = "".join(c[0] for c in channels if c.endswith("rotation"))
    parts = ([f"pos {pos}"] if pos else []) + ([f"rot {rot}"] if rot else [])
    return f"{len(channels)} ch: {', '.join(parts) or 'none'}"


def run() -> None:
    """Entry point that keeps the exit codes stable for scripts."""
    sys.exit(app())
