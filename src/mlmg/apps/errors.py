"""The command line's one error path: an MlmgError prints as one plain line and exits with status 2."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import TypeVar

import typer
from rich.console import Console
from rich.text import Text

from mlmg.errors import MlmgError

err_console = Console(stderr=True, markup=False, emoji=False, highlight=False)
F = TypeVar("F", bound=Callable[..., object])


def user_errors(func: F) -> F:
    """Turn an MlmgError into a one-line message and exit status 2, never a traceback.

    The message is printed as plain text: a clip or file named ``[/]`` is not rich markup."""

    @functools.wraps(func)
    def wrapper(*args: object, **kwargs: object) -> object:
        try:
            return func(*args, **kwargs)
        except MlmgError as exc:
            err_console.print(Text("error: ", style="bold red") + Text(str(exc)), highlight=False, soft_wrap=True,
                              emoji=False)
            raise typer.Exit(2) from None

    return wrapper  # type: ignore[return-value]
