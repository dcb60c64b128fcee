"""The Motion Script syntax tree: what was written and where, before any name means anything.

Names are resolved later against a graph (the planner's job), so every node keeps the user's
spelling and 1-based line/column: later errors and ``explain`` can point back at the text.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Operator = Literal["and", "with"]


@dataclass(frozen=True, slots=True)
class Term:
    """One <simple-command>: a motion name or tag, optionally on a named graph.

    ``sub`` is set when the graph name is ``Sub`` (any case): "the next layer down" rather than a
    graph called Sub; ``graph`` still holds the spelling as written.
    """

    graph: str | None
    word: str
    sub: bool
    line: int
    column: int  # where the term starts: the graph name if there is one, else the word
    word_column: int  # where the motion name or tag starts

    def __str__(self) -> str:
        return self.word if self.graph is None else f"{self.graph} {self.word}"


@dataclass(frozen=True, slots=True)
class Link:
    """The operator between two terms, normalized to lower case, and where it was written."""

    op: Operator
    column: int


@dataclass(frozen=True, slots=True)
class Hybrid:
    """A <hybrid-command>, flat: ``links[i]`` joins ``terms[i]`` and ``terms[i + 1]``.

    The grammar is right-associative, so ``A with B and C`` reads ``A with (B and C)``.
    """

    terms: tuple[Term, ...]
    links: tuple[Link, ...]

    def __post_init__(self) -> None:
        if not self.terms or len(self.links) != len(self.terms) - 1:
            raise ValueError("a hybrid command needs n terms and n - 1 links")

    @property
    def ops(self) -> tuple[Operator, ...]:
        """The operators alone, in order."""
        return tuple(link.op for link in self.links)


@dataclass(frozen=True, slots=True)
class Command:
    """One line of Motion Script: a hybrid command, held for ``duration_s`` seconds if given."""

    hybrid: Hybrid
    duration_s: float | None  # None: no ``for``, the command holds until the next one
    line: int
    column: int  # where ``source_text`` starts in its line
    source_text: str  # the command as written, without comment or surrounding blanks
    duration_text: str | None  # the time as written, e.g. "2.5 sec"


@dataclass(frozen=True, slots=True)
class Script:
    """Commands run in order; ``source`` names where they came from (a path), for messages."""

    commands: tuple[Command, ...]
    source: str | None
