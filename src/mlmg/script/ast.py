"""The Motion Script syntax tree: what was written and where, before any name means anything.

Names are resolved later against a graph (the planner's job), so every node keeps the user's
spelling and 1-based line/column: later errors and ``explain`` can point back at the text. Goal
clauses keep their numbers as written too: which length unit bare numbers are in is the graph's
to say (``graph.units``), and a path file is read by the resolver, not the parser.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

Operator = Literal["and", "with", ","]  # "," sets siblings side by side
GoalKind = Literal["to", "along", "turn", "face"]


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

    The grammar is right-associative, so ``A with B and C`` reads ``A with (B and C)``; a ``,``
    binds looser than ``and``: ``A with B and C, D`` sets (B and C) and D side by side below A.
    Siblings end the chain (no ``with`` after a ``,``: it could hang below either). It is empty
    only in a ``TURN``/``FACE`` command without parts: the goal is all it asks.
    """

    terms: tuple[Term, ...]
    links: tuple[Link, ...]

    def __post_init__(self) -> None:
        if len(self.links) != max(len(self.terms) - 1, 0):
            raise ValueError("a hybrid command needs n terms and n - 1 links")
        ops = self.ops
        if "," in ops and "with" in ops[ops.index(",") :]:
            raise ValueError("a hybrid command has no 'with' after a ','")

    @property
    def ops(self) -> tuple[Operator, ...]:
        """The operators alone, in order."""
        return tuple(link.op for link in self.links)


@dataclass(frozen=True, slots=True)
class Coordinate:
    """One number of a point, with the length unit written after it (lower case), if any."""

    value: float
    unit: str | None  # "m", "cm", "mm", "in" or "ft"; None: the graph's own unit
    column: int


@dataclass(frozen=True, slots=True)
class Point:
    """Ground coordinates ``(x, z)`` as written."""

    x: Coordinate
    z: Coordinate
    column: int  # the "("
    text: str


@dataclass(frozen=True, slots=True)
class GoalClause:
    """Where a command sends the root: ``to`` a point, ``along`` points or a path file, a
    ``turn`` to the ``side`` by ``degrees`` or to ``face`` a point."""

    kind: GoalKind
    column: int  # the keyword
    text: str  # the clause as written
    points: tuple[Point, ...] = ()
    path_file: str | None = None  # ``along FILE``, without quotes
    path_column: int = 0  # where FILE is written
    side: Literal["left", "right"] | None = None  # ``turn``
    degrees: float | None = None  # ``turn``, as written

    @property
    def turn_radians(self) -> float:
        """A turn's change of heading: positive to the left (about +Y, as headings are)."""
        if self.degrees is None:
            raise ValueError("not a turn")
        return math.radians(self.degrees) * (1.0 if self.side == "left" else -1.0)


@dataclass(frozen=True, slots=True)
class Command:
    """One line of Motion Script: a hybrid command, held for ``duration_s`` seconds if given,
    with a goal for the root if it names one."""

    hybrid: Hybrid
    duration_s: float | None  # None: no ``for``, the command holds until the next one
    line: int
    column: int  # where ``source_text`` starts in its line
    source_text: str  # the command as written, without comment or surrounding blanks
    duration_text: str | None  # the time as written, e.g. "2.5 sec"
    goal: GoalClause | None = None


@dataclass(frozen=True, slots=True)
class Script:
    """Commands run in order; ``source`` names where they came from (a path), for messages."""

    commands: tuple[Command, ...]
    source: str | None
