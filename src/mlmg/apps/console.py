"""The consoles the command line prints on: plain text (names from files are printed as they are),
wrapped to the terminal's width on a terminal and not at all into a file or a pipe, where a line
broken mid-phrase (``Y up`` / ``(detected)``) would be read by the next program as two."""

from __future__ import annotations

from rich.console import Console, ConsoleDimensions

UNWRAPPED_WIDTH = 100_000  # a file or a pipe: wider than any line mlmg prints


class PlainConsole(Console):
    """A rich Console without markup, emoji or highlighting whose width is the terminal's when it
    writes to one, ``COLUMNS`` when that is set, and otherwise wide enough that nothing wraps."""

    def __init__(self, *, stderr: bool = False) -> None:
        super().__init__(stderr=stderr, markup=False, emoji=False, highlight=False)

    @property
    def size(self) -> ConsoleDimensions:
        """The terminal's size, or an unwrapped width off a terminal (rich would take the width of
        whichever standard stream is a terminal, stdin's for ``mlmg info x | cat``)."""
        dimensions = super().size
        if self.is_terminal or self._width is not None or (self._environ.get("COLUMNS") or "").isdigit():
            return dimensions
        return ConsoleDimensions(UNWRAPPED_WIDTH, dimensions.height)

    @size.setter
    def size(self, new_size: tuple[int, int]) -> None:
        self._width, self._height = new_size


console = PlainConsole()
err_console = PlainConsole(stderr=True)
