"""The command line's one error path: an MlmgError prints as one plain line and exits with status 2."""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import Any, TypeVar

import typer
from rich.text import Text
from typer import rich_utils
from typer.core import TyperOption

from mlmg.apps.console import err_console
from mlmg.errors import MlmgError
from mlmg.names import plain

F = TypeVar("F", bound=Callable[..., object])
_option_type = TyperOption.display_type_rich


def _flag_shows_no_type(self: TyperOption, ctx: object) -> str | None:
    """A flag takes no value, so --help shows no ``<bool>`` after it (typer shows one for every
    option; this is the only place the help's type column is decided, so it is replaced here)."""
    return None if self.is_flag and self.metavar is None else _option_type(self, ctx)


TyperOption.display_type_rich = _flag_shows_no_type  # type: ignore[method-assign]


def print_error(message: str) -> None:
    """``error: message`` on stderr, as plain text on one line (a script's carets on the lines
    after it), with every character a terminal would act on escaped: names come from files."""
    text = Text("error: ", style="bold red") + Text(plain(message, keep="\n\t"))
    err_console.print(text, highlight=False, soft_wrap=True, emoji=False)


class OneLineTyper(typer.Typer):
    """A Typer app whose usage mistakes (a bad option value, a missing argument, an unknown
    option) print one ``error:`` line naming the command's --help, like every other error,
    instead of a usage block and a framed panel. Only the real entry point (``mlmg``,
    ``python -m mlmg``) comes through here; typer's test runner calls the command directly."""

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        kwargs["standalone_mode"] = False
        try:
            code = super().__call__(*args, **kwargs)
        except typer.Abort:
            print_error("aborted")
            sys.exit(1)
        except typer.TyperException as exc:  # click's ClickException, as typer vendors it
            ctx = getattr(exc, "ctx", None)
            if type(exc).__name__ == "NoArgsIsHelpError":  # the help is the answer: typer shows it
                rich_utils.rich_format_error(exc)
            else:
                hint = f" (see `{ctx.command_path} --help`)" if ctx is not None else ""
                print_error(exc.format_message() + hint)
            sys.exit(getattr(exc, "exit_code", 2))
        sys.exit(code if isinstance(code, int) else 0)


def user_errors(func: F) -> F:
    """Turn an MlmgError into a one-line message and exit status 2, never a traceback.

    The message is printed as plain text: a clip or file named ``[/]`` is not rich markup."""

    @functools.wraps(func)
    def wrapper(*args: object, **kwargs: object) -> object:
        try:
            return func(*args, **kwargs)
        except MlmgError as exc:
            print_error(str(exc))
            raise typer.Exit(2) from None

    return wrapper  # type: ignore[return-value]
