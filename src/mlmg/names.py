"""Looking names up the way a user types them: case-insensitive, with close matches as a hint.

Layers, clips, tags, joints and REPL commands all go through here, so every "did you mean"
reads the same."""

from __future__ import annotations

import difflib
import re
from collections.abc import Sequence

from mlmg.errors import MlmgError

_ESCAPES = {"\n": "\\n", "\r": "\\r", "\t": "\\t"}


def plain(text: str, keep: str = "") -> str:
    """``text`` with every character a terminal could act on (escape sequences, bells, line
    breaks, bidi overrides: anything not printable) written as a Python escape, e.g. ``\\x1b``,
    so a name read from a file prints as one line that is only itself; ``keep`` is let through
    (a message's own line breaks)."""
    if text.isprintable():
        return text
    return "".join(ch if ch.isprintable() or ch in keep else _escape(ch) for ch in text)


def shortened(text: str, limit: int = 40) -> str:
    """``text`` cut to ``limit`` characters, ``...`` marking the cut: a quoted value stays one short line."""
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _escape(ch: str) -> str:
    code = ord(ch)
    if ch in _ESCAPES:
        return _ESCAPES[ch]
    return f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}" if code < 0x10000 else f"\\U{code:08x}"


def close_matches(word: str, choices: Sequence[str], n: int = 3, cutoff: float = 0.6) -> list[str]:
    """Up to ``n`` of ``choices`` that look like ``word``, compared without case, best first."""
    lowered: dict[str, str] = {}
    for choice in choices:
        lowered.setdefault(choice.lower(), choice)
    return [lowered[m] for m in difflib.get_close_matches(word.lower(), list(lowered), n=n, cutoff=cutoff)]


def did_you_mean(word: str, choices: Sequence[str], cutoff: float = 0.6) -> str:
    """``"; did you mean A, B?"`` for the close matches of ``word``, or ``""`` if there are none."""
    close = close_matches(word, choices, cutoff=cutoff)
    return f"; did you mean {', '.join(close)}?" if close else ""


class NameIndex:
    """Names to their positions, looked up without case; built once, O(1) per look-up."""

    def __init__(self, names: Sequence[str], what: str, error: type[MlmgError] = MlmgError):
        self.names = list(names)
        self.what = what
        self.error = error
        self._index: dict[str, int] = {}
        for i, name in enumerate(self.names):
            self._index.setdefault(name.lower(), i)

    def get(self, name: str) -> int | None:
        return self._index.get(name.lower())

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and name.lower() in self._index

    def find(self, name: str) -> int:
        """The position of ``name``, or ``error`` naming it with close matches (or the list if short)."""
        i = self.get(name)
        if i is not None:
            return i
        hint = did_you_mean(name, self.names, cutoff=0.5)
        if not hint and len(self.names) <= 12:
            hint = f"; {self.what}s: {', '.join(self.names)}"
        raise self.error(f"no {self.what} named {name!r}{hint}")


# Motion Script's words (script/grammar.lark: WORD and the keywords), for code below the script
# layer that makes names a user will type, such as `mlmg init`; a test keeps the two in step.
_SCRIPT_WORD = re.compile(r"[^\W\d][\w.\-]*")
_SCRIPT_KEYWORDS = re.compile(r"(?:and|with|for|seconds?|secs?|s|minutes?|mins?)", re.IGNORECASE)


def is_script_word(word: str) -> bool:
    """Whether Motion Script reads ``word`` as one motion name or tag."""
    return bool(_SCRIPT_WORD.fullmatch(word)) and not _SCRIPT_KEYWORDS.fullmatch(word)
