"""Path files for ``WALK along FILE``: the ground points (x, z) of a path, as JSON or CSV.

- JSON: a list of ``[x, z]`` pairs, or ``{"points": [...]}``, which may name the numbers' length
  unit (``"units": "m"``; without it they are in the graph files' unit, as bare numbers are).
- CSV: two columns, x and z, separated by a comma, semicolon, tab or blanks; an optional header
  line; blank lines and ``#`` comments skipped.

Only regular files are read (a FIFO or a device would block or never end), at most
``MAX_BYTES``, and at most ``MAX_POINTS`` points. A bad file is a :class:`PathFileError` naming
the line (and for JSON the point) that is wrong.
"""

from __future__ import annotations

import json
import math
import os
import re
import stat
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mlmg.motion.units import METRES

MAX_BYTES = 1 << 20  # 1 MiB: a 15 m path sampled every centimetre is 30 kB
MAX_POINTS = 20_000
_CELLS = re.compile(r"\s*[,;\t]\s*|\s+")


class PathFileError(Exception):
    """A path file that cannot be used: ``where`` is ``file`` or ``file:line``."""

    def __init__(self, where: str, message: str):
        super().__init__(f"{where}: {message}")
        self.where = where
        self.message = message


@dataclass(frozen=True)
class PathPoints:
    """The points of a path file, (n, 2), and the length unit they are in (None: the graph's)."""

    points: np.ndarray
    unit: str | None


def read_path_file(path: Path, shown: str) -> PathPoints:
    """Read a path file (``shown`` is how messages name it: as the user wrote it)."""
    data = _read_bytes(path, shown)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise PathFileError(f"{shown}:{line}", "not UTF-8 text") from None
    json_file = path.suffix.lower() == ".json"
    found = _json_points(text, shown) if json_file else PathPoints(_csv_points(text, shown), None)
    n = len(found.points)
    if n < 2:
        raise PathFileError(shown, f"a path needs at least two points, found {n}")
    if n > MAX_POINTS:
        raise PathFileError(shown, f"{n:,} points: at most {MAX_POINTS:,}")
    return found


def _read_bytes(path: Path, shown: str) -> bytes:
    """At most MAX_BYTES + 1 bytes of a regular file; opened without blocking, so a FIFO is
    refused instead of waiting for a writer."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise PathFileError(shown, f"cannot read it: {exc.strerror}") from None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise PathFileError(shown, "not a regular file (a path must be a file on disk)")
        data = _read_all(fd, MAX_BYTES + 1)
    except OSError as exc:
        raise PathFileError(shown, f"cannot read it: {exc.strerror}") from None
    finally:
        os.close(fd)
    if len(data) > MAX_BYTES:
        raise PathFileError(shown, f"over the {MAX_BYTES >> 20} MiB limit")
    return data


def _read_all(fd: int, limit: int) -> bytes:
    """Up to ``limit`` bytes, however the reads come."""
    chunks, size = [], 0
    while size < limit:
        chunk = os.read(fd, limit - size)
        if not chunk:
            break
        chunks.append(chunk)
        size += len(chunk)
    return b"".join(chunks)


def _csv_points(text: str, shown: str) -> np.ndarray:
    rows: list[tuple[float, float]] = []
    seen_data = False
    for number, line in enumerate(text.splitlines(), start=1):
        body = line.split("#", 1)[0].strip()
        if not body:
            continue
        cells = _CELLS.split(body)
        values = [_number(c) for c in cells]
        if not seen_data and None in values and len(cells) == 2:
            seen_data = True  # a header: the first line only
            continue
        seen_data = True
        if len(cells) != 2:
            raise PathFileError(f"{shown}:{number}", f"expected two columns (x, z), found {len(cells)}")
        bad = next((c for c, v in zip(cells, values, strict=True) if v is None), None)
        if bad is not None:
            raise PathFileError(f"{shown}:{number}", f"expected a number, found {_short(bad)}")
        x, z = values
        assert x is not None and z is not None
        rows.append((x, z))
        if len(rows) > MAX_POINTS:
            break
    return np.array(rows, dtype=np.float64).reshape(-1, 2)


def _number(cell: str) -> float | None:
    """A finite number, or None."""
    try:
        value = float(cell)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


def _json_points(text: str, shown: str) -> PathPoints:
    try:
        top = json.loads(text)
    except RecursionError:
        raise PathFileError(shown, "JSON nested too deep") from None
    except json.JSONDecodeError as exc:
        raise PathFileError(f"{shown}:{exc.lineno}", f"not JSON: {exc.msg}") from None
    unit = None
    if isinstance(top, dict):
        unknown = sorted(set(top) - {"points", "units"})
        if "points" not in top or unknown:
            what = f"unknown key {unknown[0]!r}" if unknown else "no 'points'"
            raise PathFileError(shown, f'expected [[x, z], ...] or {{"points": [[x, z], ...]}}: {what}')
        unit = top.get("units")
        if unit is not None and unit not in METRES:
            raise PathFileError(shown, f"'units' is one of {', '.join(METRES)}, not {_short(json.dumps(unit))}")
        top = top["points"]
    if not isinstance(top, list):
        raise PathFileError(shown, f'expected [[x, z], ...] or {{"points": [[x, z], ...]}}, found {_kind(top)}')
    rows = []
    for i, point in enumerate(top[: MAX_POINTS + 1]):
        ok = isinstance(point, list) and len(point) == 2 and all(_is_number(v) for v in point)
        if not ok:
            line = _line_of_item(text, i)
            where = shown if line is None else f"{shown}:{line}"
            found = _short(json.dumps(point))
            raise PathFileError(where, f"point {i + 1}: expected [x, z], two numbers, found {found}")
        rows.append((float(point[0]), float(point[1])))
    return PathPoints(np.array(rows, dtype=np.float64).reshape(-1, 2), unit)


def _is_number(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _line_of_item(text: str, index: int) -> int | None:
    """The line of item ``index`` of the points list (the top list, or the one under the last
    "points" key, as json reads it), found by decoding the text one value at a time (json gives
    no positions of its own); None if the text is laid out in a way this walk does not follow."""
    decoder = json.JSONDecoder()
    try:
        at = _skip(text, 0)
        if text.startswith("{", at):
            at, points_at = _skip(text, at + 1), -1
            while not text.startswith("}", at):
                key, at = decoder.raw_decode(text, at)
                at = _skip(text, _skip(text, at) + 1)  # past ':'
                points_at = at if key == "points" else points_at
                _, at = decoder.raw_decode(text, at)
                at = _skip(text, at)
                at = _skip(text, at + 1) if text.startswith(",", at) else at
            at = points_at
        if not text.startswith("[", at):
            return None
        at = _skip(text, at + 1)
        for _ in range(index):
            _, at = decoder.raw_decode(text, at)
            at = _skip(text, _skip(text, at) + 1)  # past ','
    except (ValueError, IndexError):
        return None
    return text.count("\n", 0, at) + 1


def _skip(text: str, at: int) -> int:
    while at < len(text) and text[at] in " \t\r\n":
        at += 1
    return at


def _kind(value: object) -> str:
    return {dict: "an object", str: "a string", bool: "true or false", type(None): "null"}.get(type(value), "a number")


def _short(text: str) -> str:
    return repr(text if len(text) <= 40 else text[:37] + "...")
