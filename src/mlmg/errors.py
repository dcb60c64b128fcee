"""One exception family for everything a user can get wrong.

Every error carries enough context (file, line, frame, key) to be fixed without a traceback;
the CLI prints ``str(error)`` and exits with status 2.
"""

from __future__ import annotations

from pathlib import Path


class MlmgError(Exception):
    """Base class: a problem with the user's input or request, not a bug in mlmg."""


class LocatedError(MlmgError):
    """An error that points at a place in a file: ``path:line: message``."""

    def __init__(self, message: str, path: str | Path | None = None, line: int | None = None):
        self.message = message
        self.path = str(path) if path is not None else None
        self.line = line
        where = ""
        if self.path is not None:
            where = self.path + (f":{line}" if line is not None else "") + ": "
        elif line is not None:
            where = f"line {line}: "
        super().__init__(where + message)


class BVHError(LocatedError):
    """A BVH file that cannot be read as written, or clips that cannot be used together."""


class GLTFError(LocatedError):
    """A glTF file whose skeleton or animations cannot be read."""


class ConfigError(LocatedError):
    """A project config (TOML) with a missing, unknown or ill-typed key."""


class BuildError(MlmgError):
    """The graph build cannot produce a usable graph (e.g. a threshold leaves no transition)."""


class GraphFileError(LocatedError):
    """A .mlmg file that is truncated, corrupted, foreign or from a newer mlmg."""


class RequestError(MlmgError):
    """A run-time request the controller cannot meet (rule 1, no path, unknown clip...)."""


class ScriptError(LocatedError):
    """A Motion Script problem: syntax (with line, column and caret) or meaning."""


class OutputError(LocatedError):
    """An output that cannot be written: a missing or read-only folder, a directory, a read-only file."""
