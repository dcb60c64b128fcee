"""A fused one-pass number scanner for BVH MOTION blocks (numba).

It reads every number and counts the numbers on each line in the same pass, so a malformed
line is found exactly (by line) at no extra cost, and one pass over the text is what makes
loading a whole library quick (docs/benchmarks.md, BVH reading).
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

_POW10 = np.array([10.0**i for i in range(309)])


def _word_key(word: str) -> int:
    """The same rolling key the scanner computes for a lower-cased word."""
    key = 0
    for ch in word:
        key = key * 131 + ord(ch)
    return key


_NAN = _word_key("nan")
_INF = _word_key("inf")
_INFINITY = _word_key("infinity")


@numba.njit(cache=True, nogil=True)
def _scan(buf: np.ndarray, pow10: np.ndarray, capacity: int, n_channels: int, frame_cap: int):  # noqa: ANN202
    """Return (values, count, frame_lines, filled, last_filled, wrong_line, wrong_got, wrong_frame,
    bad_line, bad_col, bad_pos).

    Only the first ``capacity`` numbers are stored (more means a malformed file, which the
    counts below show); ``count`` counts them all. Never growing ``values`` keeps the loop
    about 2.5 times faster: a reassigned array defeats numba's optimisation of the stores.

    Nothing is kept per line, so a file of 100 M blank lines costs no memory: ``frame_lines``
    holds the line (0-based, within ``buf``) of each of the first ``frame_cap`` lines that hold
    numbers, ``filled`` counts those lines and ``last_filled`` is the last of them. The first line
    whose count is not ``n_channels`` is ``wrong_line`` (-1: none), with its count and how many
    lines with numbers came before it.

    ``bad_line >= 0`` marks the first token that is not a number (line index, byte column, byte
    offset in ``buf``). ``nan``/``inf``/``infinity`` are read as such, so the caller can report
    non-finite values by frame.
    """
    n = buf.size
    values = np.empty(capacity, dtype=np.float64)
    frame_lines = np.empty(frame_cap, dtype=np.int64)
    filled = 0
    last_filled = -1
    wrong_line = -1
    wrong_got = 0
    wrong_frame = 0
    count = 0
    line = 0
    line_start = 0
    in_line_count = 0
    i = 0
    while i <= n:
        c = buf[i] if i < n else 10  # the end of the buffer ends its last line
        if c == 10:  # newline
            if in_line_count:
                if in_line_count != n_channels and wrong_line < 0:
                    wrong_line, wrong_got, wrong_frame = line, in_line_count, filled
                if filled < frame_cap:
                    frame_lines[filled] = line
                filled += 1
                last_filled = line
            line += 1
            in_line_count = 0
            i += 1
            line_start = i
            continue
        if c <= 32:
            i += 1
            continue
        start = i
        negative = False
        if c == 45 or c == 43:  # - +
            negative = c == 45
            i += 1
        mant = 0
        digits = 0
        exp10 = 0
        seen_digit = False
        while i < n and 48 <= buf[i] <= 57:
            seen_digit = True
            if digits < 18:
                mant = mant * 10 + (buf[i] - 48)
                if mant:
                    digits += 1
            else:
                exp10 += 1
            i += 1
        if i < n and buf[i] == 46:  # .
            i += 1
            while i < n and 48 <= buf[i] <= 57:
                seen_digit = True
                if digits < 18:
                    mant = mant * 10 + (buf[i] - 48)
                    exp10 -= 1
                    if mant:
                        digits += 1
                i += 1
        value = 0.0
        ok = seen_digit
        if ok and i < n and (buf[i] == 101 or buf[i] == 69):  # e E
            i += 1
            eneg = False
            if i < n and (buf[i] == 45 or buf[i] == 43):
                eneg = buf[i] == 45
                i += 1
            e = 0
            eseen = False
            while i < n and 48 <= buf[i] <= 57:
                eseen = True
                if e < 100000:
                    e = e * 10 + (buf[i] - 48)
                i += 1
            ok = eseen
            exp10 += -e if eneg else e
        if ok:
            value = float(mant)
            if mant and exp10 > 0:  # a zero mantissa stays 0 whatever the exponent ('0e999')
                value = value * pow10[exp10] if exp10 < 309 else np.inf
            elif exp10 < 0:
                ex = -exp10
                while ex > 308:
                    value /= 1e308
                    ex -= 308
                value /= pow10[ex]
        elif not seen_digit:
            # nan / inf / infinity, case-insensitive
            j = i
            word = 0
            length = 0
            while j < n and buf[j] > 32 and length < 9:
                ch = buf[j] | 32
                word = word * 131 + ch
                length += 1
                j += 1
            if length == 3 and word == _NAN:
                value = np.nan
                ok = True
                i = j
            elif (length == 3 and word == _INF) or (length == 8 and word == _INFINITY):
                value = np.inf
                ok = True
                i = j
        if not ok or (i < n and buf[i] > 32):
            return (values, count, frame_lines, filled, last_filled, wrong_line, wrong_got, wrong_frame,
                    line, start - line_start, start)
        if count < capacity:
            values[count] = -value if negative else value
        count += 1
        in_line_count += 1
    return values, count, frame_lines, filled, last_filled, wrong_line, wrong_got, wrong_frame, -1, -1, -1


class Motion(NamedTuple):
    """What the scanner found in a MOTION block (lines counted from 0 within it)."""

    values: np.ndarray  # the first n_frames * n_channels numbers, in order
    frame_lines: np.ndarray  # the line of each of the first n_frames + 1 lines holding numbers
    filled: int  # lines holding numbers
    last_filled: int  # the last of them (-1: none)
    wrong_line: int  # the first line holding some numbers but not n_channels (-1: none)
    wrong_got: int  # how many it holds
    wrong_frame: int  # lines holding numbers before it
    bad_line: int  # the first token that is not a number: its line (-1: none),
    bad_col: int  # byte column
    bad_pos: int  # and byte offset in the block


def scan_motion(data: bytes, n_frames: int, n_channels: int) -> Motion:
    """Every number in ``data``, counted by line against ``n_channels`` numbers for each of
    ``n_frames`` frames, in memory bounded by what the frames need (never by the lines)."""
    buf = np.frombuffer(data, dtype=np.uint8)
    # Every number but the last takes at least two bytes, so a wild 'Frames:' cannot over-allocate.
    capacity = min(n_frames * n_channels, buf.size // 2 + 1)
    frame_cap = min(n_frames + 1, buf.size // (2 * max(n_channels, 1)) + 2)
    found = _scan(buf, _POW10, capacity, n_channels, frame_cap)
    values, count = found[0], found[1]
    return Motion(values[: min(count, capacity)], found[2][: min(found[3], frame_cap)],
                  *(int(x) for x in found[3:]))
