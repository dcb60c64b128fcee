"""Motion Script, the command language: ``WALK with Upper-Body TALK for 10 sec``.

This package is the syntax layer: text in, a syntax tree (``ast``) out, or a
:class:`ScriptSyntaxError` pointing at every bad line. Meaning (names, layers) comes later.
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
