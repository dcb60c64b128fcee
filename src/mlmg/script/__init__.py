"""Motion Script, the command language: ``WALK with Upper-Body TALK for 10 sec``.

Syntax: text in, a syntax tree (``ast``) out, or a :class:`ScriptSyntaxError` pointing at every
bad line (``parser``, on ``grammar.lark``). Meaning: ``resolver`` says which graph and clips each
term goes to, and why; ``runner`` stages a command's layer requests on a live controller and
holds its ``for`` durations. The syntax names are exported here; the meaning's live in their
modules, as they need a graph.
"""

from mlmg.script.ast import Command, Hybrid, Link, Operator, Script, Term
from mlmg.script.parser import (
    MAX_LINE_CHARS,
    MAX_SCRIPT_CHARS,
    ScriptSyntaxError,
    SyntaxProblem,
    completion_context,
    parse_command,
    parse_script,
)

__all__ = [
    "MAX_LINE_CHARS",
    "MAX_SCRIPT_CHARS",
    "Command",
    "Hybrid",
    "Link",
    "Operator",
    "Script",
    "ScriptSyntaxError",
    "SyntaxProblem",
    "Term",
    "completion_context",
    "parse_command",
    "parse_script",
]
