"""A fused one-pass number scanner for BVH MOTION blocks (numba).

It reads every number and counts the numbers on each line in the same pass, so a malformed
line is found exactly (by line) at no extra cost, and one pass over the text is what makes
loading a whole library quick (docs/benchmarks.md, BVH reading).
"""

from __future__ import annotations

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
def _grown(counts: np.ndarray, size: int) -> np.ndarray:
    """``counts`` copied into the start of a zeroed array of ``size`` (>= counts.size) by a loop: a
    slice assignment would compile numba's shape-mismatch error message, string formatting that
    would weigh on the scanner's compile time (a fresh clone's first load)."""
    out = np.zeros(size, dtype=np.int64)
    for k in range(counts.size):
        out[k] = counts[k]
    return out


@numba.njit(cache=True, nogil=True)
def _scan(buf: np.ndarray, pow10: np.ndarray, capacity: int):  # noqa: ANN202
    """Return (values, count, numbers-per-line, lines, bad_line, bad_col).

    Only the first ``capacity`` numbers are stored (more means a malformed file, which the
    per-line counts already show); ``count`` counts them all. Never growing ``values`` keeps the
    loop about 2.5 times faster: a reassigned array defeats numba's optimisation of the stores.

    ``bad_line >= 0`` marks the first token that is not a number (line index within ``buf``,
    0-based, and byte column). ``nan``/``inf``/``infinity`` are read as such, so the caller can
    report non-finite values by frame.
    """
    n = buf.size
    values = np.empty(capacity, dtype=np.float64)
    per_line = np.zeros(16, dtype=np.int64)
    count = 0
    line = 0
    line_start = 0
    in_line_count = 0
    i = 0
    while i < n:
        c = buf[i]
        if c == 10:  # newline
            if line >= per_line.size:
                per_line = _grown(per_line, per_line.size * 2)
            per_line[line] = in_line_count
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
            return values, count, per_line, line, line, start - line_start
        if count < capacity:
            values[count] = -value if negative else value
        count += 1
        in_line_count += 1
    if line >= per_line.size:
        per_line = _grown(per_line, per_line.size + 1)
    per_line[line] = in_line_count
    return values, count, per_line, line + 1, -1, -1


def scan_numbers(data: bytes, expected: int) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Numbers in ``data`` (the first ``expected`` of them) and how many stood on each line.

    Returns (values, numbers_per_line, bad_line, bad_column); ``bad_line`` is -1 when every
    token was a number.
    """
    buf = np.frombuffer(data, dtype=np.uint8)
    # Every number but the last takes at least two bytes, so a wild 'Frames:' cannot over-allocate.
    capacity = min(expected, buf.size // 2 + 1)
    values, count, per_line, lines, bad_line, bad_col = _scan(buf, _POW10, capacity)
    return values[: min(count, capacity)], per_line[:lines], int(bad_line), int(bad_col)
