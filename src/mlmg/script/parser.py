"""Motion Script text -> syntax tree (``ast.py``), with errors a user can act on.

The grammar is ``grammar.lark`` (LALR, basic lexer). Lark is fed one token at a time so that a
syntax error knows the token just before it and what the grammar would have taken there, and can
say so in plain words, with a caret under the spot, instead of lark's terminal names.
"""

from __future__ import annotations

import math
import re
import unicodedata
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache
from importlib.resources import files
from pathlib import Path
from typing import TYPE_CHECKING

from lark import Lark, Token, Tree
from lark.exceptions import UnexpectedCharacters, UnexpectedToken

from mlmg.errors import ScriptError
from mlmg.motion.units import METRES
from mlmg.script.ast import Command, Coordinate, GoalClause, GoalKind, Hybrid, Link, Operator, Point, Script, Term

if TYPE_CHECKING:
    from lark.parsers.lalr_interactive_parser import InteractiveParser

MAX_LINE_CHARS = 10_000  # per command / script line: longer input is refused, never slow
MAX_SCRIPT_CHARS = 1_000_000  # a whole script
MAX_LISTED_LINES = 20  # bad lines a message lists; the rest are counted

_LINE_BREAK = re.compile(r"\r\n|\r|\n")
_UNIT_SECONDS = {"SEC": 1.0, "MIN": 60.0}
LENGTH_UNITS = tuple(METRES)  # what may follow a coordinate: m, cm, mm, in, ft
PATH_SUFFIXES = (".json", ".csv")  # what ``along FILE`` reads

# Soft keywords: the lexer reads them as WORDs, _soft() makes one its keyword where the grammar
# takes it (see grammar.lark). Where a motion word is taken too (a command's start, after a
# word), a word followed by a stop token below stays a word, so `TURN for 2 sec` is a tag TURN.
_SOFT = {"to": "TO", "along": "ALONG", "turn": "TURN", "face": "FACE", "left": "LEFT", "right": "RIGHT"}
_SOFT.update(dict.fromkeys(LENGTH_UNITS, "LENGTH"))
_STOPS = {"AND", "WITH", "FOR", "SEC", "MIN", "COMMA"}
_STOPS_AT_START = _STOPS | {"$END"}  # `TURN` alone is a tag, `WALK to` alone a goal cut short
_GOALS = {"TO", "ALONG", "TURN", "FACE"}  # optional: named in a message only if nothing else fits

# How a message names what the grammar would have taken, in the order it lists them.
# SEC and MIN are always acceptable together, so SEC speaks for both; LEFT for RIGHT.
_EXPECTED_WORDS = (
    ("WORD", "a motion name or tag"),
    ("LPAR", "a point '(x, z)'"),
    ("STRING", "a path file (.json or .csv)"),
    ("NUMBER", "a number"),
    ("LENGTH", "a length unit (" + ", ".join(LENGTH_UNITS) + ")"),
    ("COMMA", "','"),
    ("RPAR", "')'"),
    ("LEFT", "'left' or 'right'"),
    ("SEC", "'sec' or 'min'"),
    ("TURN", "'TURN'"),
    ("FACE", "'FACE'"),
    ("TO", "'to'"),
    ("ALONG", "'along'"),
    ("AND", "'and'"),
    ("WITH", "'with'"),
    ("FOR", "'for'"),
    ("$END", "the end of the line"),
)
_KINDS = {
    "AND": "and",
    "WITH": "with",
    "FOR": "for",
    "NUMBER": "number",
    "SEC": "unit",
    "MIN": "unit",
    "TO": "to",
    "ALONG": "along",
    "TURN": "turn",
    "FACE": "face",
    "LEFT": "direction",
    "RIGHT": "direction",
    "LENGTH": "length",
    "LPAR": "point",
    "COMMA": "comma",  # a point's; a sibling's is "sibling" (completion_context)
    "RPAR": "close",
    "STRING": "file",
    "$END": "end",
}
_PUNCTUATION = ("LPAR", "RPAR", "COMMA")
_OPERATORS: dict[str, Operator] = {"AND": "and", "WITH": "with", "COMMA": ","}
_KEYWORD_TOKENS = ("AND", "WITH", "FOR", "TO", "ALONG", "TURN", "FACE", "LEFT", "RIGHT")
_EXCERPT_BEFORE = 50  # a long line is shown as a window this far left of the caret ...
_EXCERPT_WIDTH = 100  # ... and this wide
_QUOTE_MAX = 40  # longest word quoted whole in a message


@dataclass(frozen=True, slots=True)
class SyntaxProblem:
    """One bad line: where, what went wrong in plain words, and the line itself for the caret."""

    line: int
    column: int
    message: str
    text: str  # the whole line as written, without its line break

    @property
    def caret(self) -> str:
        """The line (a window of it if long) and, below it, a caret under the column."""
        i = self.column - 1
        start = max(0, min(i - _EXCERPT_BEFORE, len(self.text) - _EXCERPT_WIDTH))
        end = start + _EXCERPT_WIDTH
        head = "..." if start else ""
        tail = "..." if end < len(self.text) else ""
        shown = "".join(_shown(ch) for ch in self.text[start:end])
        pad = "".join(_pad(_shown(ch)) for ch in self.text[start:i])
        return f"{head}{shown}{tail}\n{' ' * len(head)}{pad}^"

    def render(self) -> str:
        """'line L, column C: message' and the indented caret excerpt."""
        return f"line {self.line}, column {self.column}: {self.message}\n{_indent(self.caret)}"


class ScriptSyntaxError(ScriptError):
    """Motion Script that does not parse: every bad line, each with its column and caret.

    ``problems`` lists the first ``MAX_LISTED_LINES`` and ``more`` counts the rest; ``column``
    and ``caret`` are the first one's, for callers that show a single command.
    """

    def __init__(
        self,
        problems: Sequence[SyntaxProblem],
        path: str | Path | None = None,
        *,
        single_command: bool = False,
        more: int = 0,
    ):
        self.problems = tuple(problems)
        self.more = more
        first = self.problems[0]
        self.column = first.column
        self.caret = first.caret
        if len(self.problems) == 1 and not more:
            message = f"column {first.column}: {first.message}\n{_indent(first.caret)}"
            line = None if single_command else first.line
        else:
            listed = "\n".join(p.render() for p in self.problems)
            tail = f"\nand {more:,} more lines with syntax errors" if more else ""
            message = f"{len(self.problems) + more:,} lines have syntax errors:\n{listed}{tail}"
            line = None
        super().__init__(message, path=path, line=line)


def parse_command(text: str) -> Command:
    """Parse one command (a REPL line); a trailing comment or line break is allowed."""
    line = text.removesuffix("\n").removesuffix("\r")
    brk = _LINE_BREAK.search(line)
    if brk is not None:
        problem = SyntaxProblem(
            1, brk.start() + 1, "a command is one line (a script takes one per line)", line
        )
    else:
        result = _parse_line(line, 1)
        if isinstance(result, Command):
            return result
        problem = result
    raise ScriptSyntaxError([problem], single_command=True)


def parse_script(text: str, source: str | Path | None = None) -> Script:
    """Parse a script, one command per line; blank lines and ``#`` comments are skipped.

    Every bad line is reported at once, in one :class:`ScriptSyntaxError` (the first
    ``MAX_LISTED_LINES`` in full, the rest counted). A line written again is parsed once: a
    script of many short lines costs a dictionary look-up a line, not a parse.
    """
    if len(text) > MAX_SCRIPT_CHARS:
        raise ScriptError(
            f"script is too long: {len(text):,} characters (at most {MAX_SCRIPT_CHARS:,})",
            path=source,
        )
    commands: list[Command] = []
    problems: list[SyntaxProblem] = []
    more = 0
    parsed: dict[str, Command | SyntaxProblem] = {}
    for number, line in enumerate(_LINE_BREAK.split(text.removeprefix("\ufeff")), start=1):
        if not line.split("#", 1)[0].strip():
            continue
        known = parsed.get(line)
        if isinstance(known, SyntaxProblem) and len(problems) == MAX_LISTED_LINES:
            more += 1  # counted, not listed: nothing to make
            continue
        result = _parse_line(line, number) if known is None else _on_line(known, number)
        parsed.setdefault(line, result)
        if isinstance(result, Command):
            commands.append(result)
        elif len(problems) < MAX_LISTED_LINES:
            problems.append(result)
        else:
            more += 1
    if problems:
        raise ScriptSyntaxError(problems, path=source, more=more)
    return Script(tuple(commands), None if source is None else str(source))


def _on_line(result: Command | SyntaxProblem, number: int) -> Command | SyntaxProblem:
    """A parsed line's result moved to line ``number`` (the same text parses the same anywhere)."""
    if isinstance(result, SyntaxProblem):
        return SyntaxProblem(number, result.column, result.message, result.text)
    terms = tuple(Term(t.graph, t.word, t.sub, number, t.column, t.word_column) for t in result.hybrid.terms)
    r = result  # the constructors, not dataclasses.replace: this runs once a line, replace is 15x slower
    return Command(Hybrid(terms, r.hybrid.links), r.duration_s, number, r.column, r.source_text, r.duration_text,
                   r.goal)  # fmt: skip


def completion_context(text: str) -> tuple[str, frozenset[str]]:
    """Split REPL input before the cursor into the word being typed and what may stand there.

    The kinds are "graph", "motion", "file" (a path file after ``along``), "and", "with", "for",
    "to", "along", "turn", "face", "direction" (``left``/``right``), "point" (its "("), "comma"
    (a point's), "close" (its ")"), "number", "length" (a length unit), "unit" (a time unit),
    "sibling" (the "," that sets a sibling beside the term before) and "end". They are
    empty when the input before the word is already wrong or the cursor is in a comment, so the
    REPL offers nothing rather than something that cannot parse.
    """
    start = len(text)
    while start and _is_word_char(text[start - 1]):
        start -= 1
    partial, before = text[start:], text[:start]
    if len(text) > MAX_LINE_CHARS or "#" in before or _LINE_BREAK.search(before):
        return partial, frozenset()
    parser, tokens, stop = _read(before, complete=True)
    if stop is not None:
        return partial, frozenset()
    kinds: set[str] = set()
    for name in parser.accepts():
        if name == "WORD":
            previous = tokens[-1].type if tokens else None
            if previous == "ALONG":
                kinds.add("file")
            else:
                kinds.update(("motion",) if previous == "WORD" else ("graph", "motion"))
        elif name == "COMMA" and not _in_point(tokens):
            kinds.add("sibling")
        else:
            kinds.add(_KINDS[name])
    if _sibling_commas(tokens) or any(t.type in ("WITH", "TO", "ALONG", "TURN", "FACE") for t in tokens):
        kinds -= {"to", "along"}  # one goal, before any `with` or `,`: the grammar alone would take more
    return partial, frozenset(kinds)


def _in_point(tokens: Sequence[Token]) -> bool:
    """Whether the tokens end inside a point's parentheses (a comma there is the point's)."""
    depth = 0
    for t in tokens:
        depth += (t.type == "LPAR") - (t.type == "RPAR")
    return depth > 0


def _sibling_commas(tokens: Sequence[Token]) -> list[Token]:
    """The commas outside points: each sets a sibling beside the terms before it."""
    out, depth = [], 0
    for t in tokens:
        depth += (t.type == "LPAR") - (t.type == "RPAR")
        if t.type == "COMMA" and depth == 0:
            out.append(t)
    return out


@cache
def _lark() -> Lark:
    """The parser, built on first use (about 15 ms) so importing mlmg stays fast."""
    grammar = files("mlmg.script").joinpath("grammar.lark").read_text(encoding="utf-8")
    return Lark(grammar, parser="lalr", lexer="basic")


def _parse_line(text: str, number: int) -> Command | SyntaxProblem:
    """One command from one line (comment included): the command, or why it is not one."""
    if len(text) > MAX_LINE_CHARS:
        return SyntaxProblem(
            number,
            MAX_LINE_CHARS + 1,
            f"line is too long: {len(text):,} characters (at most {MAX_LINE_CHARS:,})",
            text,
        )
    code = text.split("#", 1)[0]
    parser, tokens, stop = _read(code)
    if isinstance(stop, UnexpectedToken):
        token = tokens.pop()
        if token.type in _PUNCTUATION:  # as before points had them: a character names cannot hold
            return _problem(text, number, tokens, "CHAR", _found_char(token.value), token.start_pos + 1)
        return _problem(text, number, tokens, token.type, _found_token(token), token.start_pos + 1)
    if isinstance(stop, UnexpectedCharacters):
        found = _found_char(code[stop.pos_in_stream])
        return _problem(text, number, tokens, "CHAR", found, stop.pos_in_stream + 1)
    end = tokens[-1].end_pos if tokens else len(code.rstrip())
    try:
        tree = parser.feed_token(Token("$END", "", start_pos=end))
    except UnexpectedToken:
        found = "the end of the line"
        return _problem(text, number, tokens, "$END", found, end + 1)
    return _command(tree, text, number, tokens)


def _read(
    code: str, *, complete: bool = False
) -> tuple[InteractiveParser, list[Token], UnexpectedToken | UnexpectedCharacters | None]:
    """Lex and parse ``code`` token by token, stopping at the first error (without ``$END``).

    Returns the parser, the tokens fed (the last one is the rejected one if a token stopped it)
    and what stopped it, if anything: a token the grammar did not take, or, once every token
    before it was taken, a character no token starts with. ``complete``: the code ends where a
    word is being typed, so a soft keyword at its end has something (unknown) after it.
    """
    stream = _lark().lex(code)
    bad: UnexpectedCharacters | None = None

    def pull() -> Token | None:  # the next token, lexed only when needed (a bad line stops early)
        nonlocal bad
        if bad is not None:
            return None
        try:
            return next(stream)
        except StopIteration:
            return None
        except UnexpectedCharacters as exc:
            bad = exc
            return None

    parser = _lark().parse_interactive()
    tokens: list[Token] = []
    token = pull()
    while token is not None:
        following = pull()
        after = following.type if following is not None else None if complete or bad else "$END"
        token = _soft(token, parser.choices(), after)
        tokens.append(token)
        try:
            parser.feed_token(token)
        except UnexpectedToken as exc:
            return parser, tokens, exc
        token = following
    return parser, tokens, bad


def _soft(token: Token, choices: dict, after: str | None) -> Token:
    """A WORD spelled like a soft keyword becomes that keyword where the grammar takes it, unless
    a motion word fits there too and the token ``after`` it (None: not known yet) says it is one."""
    kind = _SOFT.get(token.value.casefold()) if token.type == "WORD" else None
    if kind is None or kind not in choices:
        return token
    stops = _STOPS_AT_START if kind in ("TURN", "FACE") else _STOPS
    if "WORD" in choices and after in stops:
        return token
    return Token.new_borrow_pos(kind, token.value, token)


def _problem(
    text: str,
    number: int,
    tokens: Sequence[Token],
    kind: str,
    found: str,
    column: int,
) -> SyntaxProblem:
    """Say what the grammar expected after ``tokens`` and what stood there instead.

    ``kind`` is the type of what stood there: a terminal name, "$END", or "CHAR" for a character
    no token starts with.
    """
    # A rejected token leaves lark's parser half-reduced: ask a fresh one what it would take.
    parser = _lark().parse_interactive()
    for token in tokens:
        parser.feed_token(token)
    expected = parser.accepts()
    if expected - _GOALS:
        expected -= _GOALS
    if "AND" in expected:  # a sibling's ',' is named, as goals are, only where nothing else fits
        expected.discard("COMMA")
    if "STRING" in expected:  # after `along` a word is a path file
        expected.discard("WORD")
    prev = tokens[-1] if tokens else None
    wanted = [words for name, words in _EXPECTED_WORDS if name in expected]
    where = "at the start of the command" if prev is None else f"after {_said(prev)}"
    message = f"expected {_or(wanted)} {where}, found {found}{_hint(expected, kind, tokens, found)}"
    return SyntaxProblem(number, column, message, text)


def _hint(expected: set[str], kind: str, tokens: Sequence[Token], found: str) -> str:
    """A reason to add to the message when the plain 'expected X, found Y' may puzzle."""
    types = [t.type for t in tokens[-2:]]
    if types == ["ALONG", "WORD"] and found in ("the character '/'", "the character '\\'"):
        return f" (a path holding folders goes in double quotes: along \"{tokens[-1].value}/...\")"
    if kind == "WITH" and _sibling_commas(tokens):
        return " (siblings end the command: a 'with' after a ',' could hang below any of them)"
    if "WORD" in expected:
        return {
            "NUMBER": " (names cannot start with a digit)",
            "SEC": " (time units are reserved words)",
            "MIN": " (time units are reserved words)",
            "CHAR": " (names use letters, digits, '_', '-' and '.')",
        }.get(kind, "")
    if expected == {"$END"}:
        return " (the time ends the command)"
    if "AND" in expected and kind == "WORD" and types[-1:] == ["WORD"]:
        return " (a term is at most a graph name and a motion name)"
    return ""


def _command(tree: Tree, text: str, number: int, tokens: Sequence[Token]) -> Command | SyntaxProblem:
    """Build the AST from the parse tree; numbers, paths and the goal's place are checked here."""
    command_tree, *timed = tree.children
    head, *rest = command_tree.children
    goals: list[tuple[GoalClause, str | None]] = []  # each goal, and the first `with` or `,` before it
    if head.data == "heading":
        goals.append((_heading(head, text), None))
        hybrid_tree = rest[-1] if rest else None
    else:
        hybrid_tree = head
    terms: list[Term] = []
    links: list[Link] = []
    for child in hybrid_tree.children if hybrid_tree is not None else ():
        if isinstance(child, Tree):
            simple, *goal = child.children
            terms.append(_term(simple.children, number))
            if goal:
                before = next((link.op for link in links if link.op != "and"), None)
                goals.append((_goal(goal[0], text), before))
        else:
            op: Operator = _OPERATORS[child.type]
            links.append(Link(op, child.start_pos + 1))
    problem = _goal_problem(goals, number, text)
    if problem is not None:
        return problem
    duration_s: float | None = None
    duration_text: str | None = None
    if timed:
        _for, value, unit_tree = timed
        unit = unit_tree.children[0]
        duration_s = float(value) * _UNIT_SECONDS[unit.type]
        if duration_s <= 0:
            return SyntaxProblem(
                number, value.start_pos + 1, f"duration must be positive, found {_clip(value.value)}", text
            )
        if not math.isfinite(duration_s):
            return SyntaxProblem(number, value.start_pos + 1, "duration is too long", text)
        duration_text = text[value.start_pos : unit.end_pos]
    start, end = tokens[0].start_pos, tokens[-1].end_pos
    return Command(
        Hybrid(tuple(terms), tuple(links)),
        duration_s,
        number,
        start + 1,
        text[start:end],
        duration_text,
        goals[0][0] if goals else None,
    )


def _goal_problem(goals: Sequence[tuple[GoalClause, str | None]], number: int, text: str) -> SyntaxProblem | None:
    """What is wrong with a command's goals as written: a number or path that cannot be one, a
    second goal, or a goal after a ``with`` or ``,`` (the root moves the whole body, parts go along)."""
    for goal, _ in goals:
        problem = _goal_values(goal)
        if problem is not None:
            return SyntaxProblem(number, problem[0], problem[1], text)
    if len(goals) > 1:
        first, second = goals[0][0], goals[1][0]
        message = f"a command has one goal, and this is a second ('{_keyword(first)}' at column {first.column})"
        return SyntaxProblem(number, second.column, message, text)
    if goals and goals[0][1] is not None:
        message = f"a goal moves the whole body: it goes with the first motion, before any '{goals[0][1]}'"
        return SyntaxProblem(number, goals[0][0].column, message, text)
    return None


def _goal_values(goal: GoalClause) -> tuple[int, str] | None:
    """(column, message) of a goal's first bad value, if any."""
    for point in goal.points:
        for c in (point.x, point.z):
            if not math.isfinite(c.value):
                return c.column, "number is too large"
    if goal.kind == "along" and goal.path_file is None and len(goal.points) < 2:
        return goal.column, "a path needs at least two points (for one, say 'to (x, z)')"
    if goal.path_file is not None and not goal.path_file.lower().endswith(PATH_SUFFIXES):
        return goal.path_column, f"a path file is .json or .csv, found {_quote(goal.path_file)}"
    if goal.degrees is not None and not 0 < goal.degrees <= 360:
        column = goal.column + len(goal.text) - len(goal.text.split()[-1])
        return column, f"a turn is more than 0 and at most 360 degrees, found {goal.degrees:g}"
    return None


def _keyword(goal: GoalClause) -> str:
    return goal.text.split(None, 1)[0]


def _heading(tree: Tree, text: str) -> GoalClause:
    """``TURN left|right DEGREES`` or ``FACE (x, z)``."""
    keyword = tree.children[0]
    if keyword.type == "FACE":
        return _clause("face", tree, text, points=(_point(tree.children[1], text),))
    _, side, degrees = tree.children
    return _clause("turn", tree, text, side=side.type.lower(), degrees=float(degrees))


def _goal(tree: Tree, text: str) -> GoalClause:
    """``to (x, z)``, ``along (x, z) (x, z) ...`` or ``along FILE``."""
    keyword, *rest = tree.children
    kind = "to" if keyword.type == "TO" else "along"
    if rest and isinstance(rest[0], Token):  # a file: a bare name or a quoted path
        name = rest[0].value[1:-1] if rest[0].type == "STRING" else rest[0].value
        return _clause(kind, tree, text, path_file=name, path_column=rest[0].start_pos + 1)
    return _clause(kind, tree, text, points=tuple(_point(p, text) for p in rest))


def _clause(kind: GoalKind, tree: Tree, text: str, **values: object) -> GoalClause:
    first, last = _span(tree)
    return GoalClause(kind, first.start_pos + 1, text[first.start_pos : last.end_pos], **values)  # type: ignore[arg-type]


def _point(tree: Tree, text: str) -> Point:
    _, x, _, z, _ = tree.children
    first, last = _span(tree)
    return Point(_coordinate(x), _coordinate(z), first.start_pos + 1, text[first.start_pos : last.end_pos])


def _coordinate(tree: Tree) -> Coordinate:
    value, *unit = tree.children
    return Coordinate(float(value), unit[0].value.lower() if unit else None, value.start_pos + 1)


def _span(tree: Tree) -> tuple[Token, Token]:
    """The first and last token of a subtree."""
    tokens = list(tree.scan_values(lambda v: isinstance(v, Token)))
    return tokens[0], tokens[-1]


def _term(words: Sequence[Token], number: int) -> Term:
    """A <simple-command>: one word is the motion term, two are graph name and motion term."""
    word = words[-1]
    if len(words) == 1:
        return Term(None, word.value, False, number, word.start_pos + 1, word.start_pos + 1)
    graph = words[0]
    sub = graph.value.casefold() == "sub"
    return Term(graph.value, word.value, sub, number, graph.start_pos + 1, word.start_pos + 1)


def _said(token: Token) -> str:
    """A token as a message quotes it: numbers bare (``after 2``), the rest in quotes."""
    return _clip(token.value) if token.type == "NUMBER" else _quote(token.value)


def _found_token(token: Token) -> str:
    """What stood where the grammar expected something else."""
    if token.type in _KEYWORD_TOKENS:
        return f"the keyword {_quote(token.value)}"
    if token.type in ("SEC", "MIN"):
        return f"the time unit {_quote(token.value)}"
    if token.type == "LENGTH":
        return f"the length unit {_quote(token.value)}"
    if token.type == "NUMBER":
        return f"the number {_clip(token.value)}"
    return _quote(token.value)


def _found_char(ch: str) -> str:
    """A character no token starts with; invisible ones by code point."""
    return f"the character '{ch}'" if ch.isprintable() else f"the character U+{ord(ch):04X}"


def _or(items: Sequence[str]) -> str:
    """'a', 'a or b', 'a, b or c'."""
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " or " + items[-1]


def _quote(word: str) -> str:
    return f"'{_clip(word)}'"


def _clip(word: str) -> str:
    """Keep messages short even for a 10,000-character word."""
    return word if len(word) <= _QUOTE_MAX else word[: _QUOTE_MAX - 3] + "..."


def _indent(block: str) -> str:
    return "\n".join("  " + row for row in block.split("\n"))


def _is_word_char(ch: str) -> bool:
    """The characters of a WORD or NUMBER in the grammar (``\\w``, ``.``, ``-``)."""
    return ch.isalnum() or ch in "_.-"


def _shown(ch: str) -> str:
    """Invisible characters become U+FFFD in an excerpt, so the caret still lines up."""
    return ch if ch.isprintable() or ch == "\t" else "\ufffd"


def _pad(ch: str) -> str:
    """The blank under one shown character: a tab under a tab, two columns under wide ones."""
    if ch == "\t":
        return "\t"
    if unicodedata.combining(ch):
        return ""
    return "  " if unicodedata.east_asian_width(ch) in "WF" else " "
