"""Read and write BVH for any skeleton: position channels on any joint, any Euler order.

The HIERARCHY is parsed token by token (it is small); the MOTION block, which is nearly all of
the file, is scanned in one fused numba pass. Errors name the file and the line.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from mlmg.errors import BVHError
from mlmg.fileio import atomic_write_bytes, read_input
from mlmg.motion import quat
from mlmg.motion._motion_parse import scan_motion
from mlmg.motion.axes import file_pose, file_skeleton
from mlmg.motion.clip import Clip, check_same_skeleton
from mlmg.motion.resample import MAX_FPS, MIN_FPS
from mlmg.motion.skeleton import CHANNEL_NAMES, POSITION_CHANNELS, Skeleton

_FRAMES = re.compile(rb"[ \t]*Frames[ \t]*:?[ \t]*(\S*)[ \t]*\r?", re.IGNORECASE)
_FRAME_TIME = re.compile(rb"[ \t]*Frame[ \t]+Time[ \t]*:?[ \t]*(\S*)[ \t]*\r?", re.IGNORECASE)
# Met where a channel name should be, these mean the CHANNELS count promised more names than it gave.
_HIERARCHY_KEYWORDS = ("JOINT", "End", "}", "{", "OFFSET", "CHANNELS")


MAX_DEPTH = 512  # joints nested deeper than this are refused (real skeletons have a few dozen levels)
MAX_JOINTS = 100_000
MAX_COORDINATE = 1e7  # |OFFSET| and position channels: 100 km in cm; squared and summed, still far from overflow
MAX_BYTES = 1 << 30  # files larger than this are refused unless the limit is raised (mlmg --max-input-mb)
_QUOTE_CHARS = 40  # what an error message quotes of a token or line at most
_TOKEN = re.compile(rb"[^ \t\n\r\x0b\x0c]+")  # a token of the MOTION block, for its message
_WORD = re.compile(r"\S+")  # a token of the HIERARCHY: what str.split() splits out
_SPACE = re.compile(rb"[ \t\n\r\x0b\x0c]*")
_FIELD_BYTES = 1 << 16  # of a 'Frames:' or 'Frame Time:' line, read at most (the rest cannot fit the pattern)


def _clipped(text: str) -> str:
    """A token for a message: quoted, at most _QUOTE_CHARS characters of it."""
    return repr(text if len(text) <= _QUOTE_CHARS else text[:_QUOTE_CHARS] + "...")


def _quoted(raw: bytes) -> str:
    """Text from the file for a message: quoted, clipped, bytes that are not UTF-8 shown as ``\\xNN``."""
    text = raw[: 4 * _QUOTE_CHARS].decode("utf-8", "backslashreplace")
    clipped = len(text) > _QUOTE_CHARS or len(raw) > 4 * _QUOTE_CHARS
    return "'" + (text[:_QUOTE_CHARS] + "..." if clipped else text) + "'"


def _last_line(data: bytes) -> int:
    """The number of the file's last line, where an error about its end points."""
    return max(data.count(b"\n") + (not data.endswith(b"\n")), 1)


class _Tokens:
    """Whitespace tokens of the HIERARCHY with their line numbers, for precise errors, read one at
    a time (a 40 MB header of junk held as a list of tokens took 2 GB before its first error).

    Lines are split on ``\\n`` only, as the MOTION scanner counts them, so both agree on numbers.
    ``end`` says what stops the tokens (the end of the file, or MOTION) and ``end_line`` where.
    """

    def __init__(self, text: str, path: str, end: str, end_line: int):
        self._text = text
        self._words = _WORD.finditer(text)
        self._line, self._at = 1, 0
        self._ahead = self._read()
        self.path = path
        self.end = end
        self.last_line = end_line

    def _read(self) -> tuple[str, int] | None:
        word = next(self._words, None)
        if word is None:
            return None
        self._line += self._text.count("\n", self._at, word.start())
        self._at = word.start()
        return word.group(), self._line

    def error(self, message: str, line: int | None = None) -> BVHError:
        return BVHError(message, self.path, line if line is not None else self.line())

    def line(self) -> int:
        return self._ahead[1] if self._ahead is not None else self.last_line

    def next(self, what: str) -> str:
        if self._ahead is None:
            raise self.error(f"{self.end}: expected {what}")
        tok = self._ahead[0]
        self._ahead = self._read()
        return tok

    def peek(self) -> str | None:
        return self._ahead[0] if self._ahead is not None else None

    def expect(self, word: str) -> None:
        line = self.line()
        tok = self.next(repr(word))
        if tok != word:
            raise self.error(f"expected {word!r}, found {_clipped(tok)}", line)

    def number(self, what: str) -> float:
        line = self.line()
        tok = self.next(what)
        try:
            value = float(tok)
        except ValueError:
            raise self.error(f"expected {what}, found {_clipped(tok)}", line) from None
        if not np.isfinite(value):
            raise self.error(f"{what} is {_clipped(tok)}, expected a finite number", line)
        if abs(value) > MAX_COORDINATE:
            raise self.error(f"{what} is {_clipped(tok)}, beyond the {MAX_COORDINATE:g} a position may reach", line)
        return value


def _joint_header(tokens: _Tokens, names: list[str], seen: set[str]) -> tuple[str, list[float], tuple[str, ...]]:
    """A joint's name, ``{``, OFFSET and CHANNELS lines (the tokens after ROOT or JOINT)."""
    line = tokens.line()
    name = tokens.next("a joint name")
    if name == "{":
        raise tokens.error("a joint has no name", line)
    if name in seen:
        raise tokens.error(f"duplicate joint name {_clipped(name)}", line)
    if len(names) >= MAX_JOINTS:
        raise tokens.error(f"more than {MAX_JOINTS} joints", line)
    tokens.expect("{")
    offset = _offset(tokens)
    found = tokens.peek()
    if found is not None and found != "CHANNELS":
        raise tokens.error(f"joint {_clipped(name)} has no CHANNELS line after its OFFSET (found {_clipped(found)})")
    tokens.expect("CHANNELS")
    count_line = tokens.line()
    count_tok = tokens.next("the number of channels")
    if count_tok not in ("0", "1", "2", "3", "4", "5", "6"):  # not int(): a 5,000-digit count would raise
        raise tokens.error(f"expected a channel count from 0 to 6, found {_clipped(count_tok)}", count_line)
    chans: list[str] = []
    for _ in range(int(count_tok)):
        chan_line = tokens.line()
        chan = tokens.next("a channel name")
        if chan in _HIERARCHY_KEYWORDS:
            message = f"joint {_clipped(name)} declares {count_tok} channels but names {len(chans)}"
            raise tokens.error(message, count_line)
        if chan not in CHANNEL_NAMES:
            expected = ", ".join(CHANNEL_NAMES)
            message = f"unknown channel {_clipped(chan)} on joint {_clipped(name)}; expected one of {expected}"
            raise tokens.error(message, chan_line)
        if chan in chans:
            raise tokens.error(f"channel {chan} appears twice on joint {_clipped(name)}", chan_line)
        chans.append(chan)
    return name, offset, tuple(chans)


def _offset(tokens: _Tokens) -> list[float]:
    tokens.expect("OFFSET")
    return [tokens.number(f"OFFSET {axis}") for axis in "xyz"]


def _parse_hierarchy(tokens: _Tokens) -> Skeleton:
    """The joint tree, read with an explicit stack of open joints (no recursion, any depth up to
    MAX_DEPTH), so a hostile file cannot exhaust Python's stack."""
    names: list[str] = []
    seen: set[str] = set()
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[tuple[str, ...]] = []
    end_sites: list[list[tuple[float, ...]]] = []

    def open_joint(parent: int) -> int:
        name, offset, chans = _joint_header(tokens, names, seen)
        names.append(name)
        seen.add(name)
        parents.append(parent)
        offsets.append(offset)
        channels.append(chans)
        end_sites.append([])
        return len(names) - 1

    tokens.expect("HIERARCHY")
    tokens.expect("ROOT")
    stack = [open_joint(-1)]
    while stack:
        line = tokens.line()
        tok = tokens.next("'JOINT', 'End Site' or '}'")
        if tok == "}":
            stack.pop()
        elif tok == "JOINT":
            if len(stack) >= MAX_DEPTH:
                raise tokens.error(f"joints nested more than {MAX_DEPTH} deep", line)
            stack.append(open_joint(stack[-1]))
        elif tok == "End":
            tokens.expect("Site")
            tokens.expect("{")
            end_sites[stack[-1]].append(tuple(_offset(tokens)))
            tokens.expect("}")
        else:
            raise tokens.error(f"expected 'JOINT', 'End Site' or '}}', found {_clipped(tok)}", line)
    if tokens.peek() is not None:
        raise tokens.error(f"expected 'MOTION' after the root joint's '}}', found {_clipped(tokens.peek())}")
    return Skeleton(
        names=tuple(names),
        parents=np.array(parents, dtype=np.int64),
        offsets=np.array(offsets, dtype=np.float64),
        channels=tuple(channels),
        end_sites=tuple(tuple(e) for e in end_sites),
    )


def _decode_header(data: bytes, end: int, path: str) -> str:
    """``data[:end]`` as text, decoded in place (a 40 MB header is not copied first)."""
    try:
        return str(memoryview(data)[:end], "utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        start = max(data.rfind(c, 0, exc.start) for c in b" \t\n") + 1
        token = data[start : start + 4 * _QUOTE_CHARS].split(None, 1)[0][:_QUOTE_CHARS]
        raise BVHError(f"{token!r} is not UTF-8 text (the HIERARCHY must be UTF-8)", path, line) from None


def _motion_field(
    data: bytes, pos: int, line: int, pattern: re.Pattern[bytes], what: str, path: str
) -> tuple[bytes, int, int]:
    """The value on the ``Frames:`` or ``Frame Time:`` line that must come next.

    Blank lines before it are skipped. Returns the value, its line number and the offset just past
    the line, so the next field (or the frame data) is read from there.
    """
    # past the blank lines: one regex over the whitespace and a search back to its last newline,
    # not a Python loop (nor a repeated group, which keeps state per line) over 100 M blank lines
    blank = data.rfind(b"\n", pos, _SPACE.match(data, pos).end()) + 1 or pos
    line += data.count(b"\n", pos, blank)
    end = data.find(b"\n", blank, blank + _FIELD_BYTES)
    text = data[blank : end if end >= 0 else blank + _FIELD_BYTES]
    if not text.strip() and end < 0 and blank + _FIELD_BYTES >= len(data):
        raise BVHError(f"file ends before {what!r}", path, _last_line(data))
    end = end if end >= 0 else len(data)
    match = pattern.fullmatch(text)
    if match is None:
        raise BVHError(f"expected {what!r}, found {_quoted(text.strip())}", path, line)
    return match.group(1), line, end + 1


def parse_bvh(data: bytes, path: str = "<bvh>", name: str | None = None) -> Clip:
    """Parse BVH bytes into a Clip; ``path`` is only used in error messages."""
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    motion = re.search(rb"^[ \t]*MOTION[ \t]*\r?$", data, re.MULTILINE)
    header_end = motion.start() if motion else len(data)
    motion_line = data.count(b"\n", 0, header_end) + 1
    if motion:
        tokens = _Tokens(_decode_header(data, header_end, path), path,
                         "'MOTION' comes before the HIERARCHY is complete", motion_line)
    else:
        tokens = _Tokens(_decode_header(data, len(data), path), path, "file ends inside the HIERARCHY",
                         _last_line(data))
    if tokens.peek() is None:
        raise BVHError("empty file: expected 'HIERARCHY'", path, 1)
    skeleton = _parse_hierarchy(tokens)
    if motion is None:
        raise BVHError("file ends after the HIERARCHY: no MOTION section", path, tokens.last_line)
    frames_text, frames_line, pos = _motion_field(
        data, motion.end() + 1, motion_line + 1, _FRAMES, "Frames: N", path
    )
    time_text, time_line, pos = _motion_field(data, pos, frames_line + 1, _FRAME_TIME, "Frame Time: T", path)
    try:
        n_frames = int(frames_text)
    except ValueError:
        message = f"'Frames:' must be a whole number, found {_quoted(frames_text)}"
        raise BVHError(message, path, frames_line) from None
    try:
        frame_time = float(time_text)
    except ValueError:
        message = f"'Frame Time:' must be a number, found {_quoted(time_text)}"
        raise BVHError(message, path, time_line) from None
    if n_frames <= 0:
        raise BVHError(f"the clip has no frames ('Frames: {n_frames}')", path, frames_line)
    if not np.isfinite(frame_time) or frame_time <= 0:
        message = f"'Frame Time:' must be a positive number of seconds, found {_quoted(time_text)}"
        raise BVHError(message, path, time_line)
    if not 1 / MAX_FPS <= frame_time <= 1 / MIN_FPS:  # checked before anything is sized by the rate
        message = (f"'Frame Time:' is {_quoted(time_text)}, not {1 / MAX_FPS:g} to {1 / MIN_FPS:g} s "
                   f"(mlmg reads clips of {MIN_FPS:g} to {MAX_FPS:g} frames a second)")
        raise BVHError(message, path, time_line)

    body = memoryview(data)[pos:]  # not a copy: the frames are nearly all of the file
    first_data_line = time_line + 1
    n_channels = skeleton.n_channels
    scan = scan_motion(body, n_frames, n_channels)
    if scan.bad_line >= 0:
        bad = bytes(_TOKEN.match(body, scan.bad_pos, scan.bad_pos + 4 * _QUOTE_CHARS + 1).group())
        message = f"expected a number, found {_quoted(bad)} (column {scan.bad_col + 1})"
        raise BVHError(message, path, first_data_line + scan.bad_line)
    if scan.wrong_line >= 0:
        line, got, frame = scan.wrong_line, scan.wrong_got, scan.wrong_frame
        if line == scan.last_filled and got < n_channels and frame < n_frames and not data.endswith(b"\n"):
            message = (f"file is truncated: frame {frame}, its last line, has only {got} of its "
                       f"{n_channels} values ('Frames: {n_frames}' was declared)")
        else:
            message = f"frame {frame} has {got} values, expected {n_channels} (one per channel)"
        raise BVHError(message, path, first_data_line + line)
    if scan.filled < n_frames:
        raise BVHError(
            f"file is truncated: it ends after {scan.filled} of the {n_frames} frames declared "
            "by 'Frames:'", path, _last_line(data),
        )
    if scan.filled > n_frames:
        raise BVHError(
            f"{scan.filled} frame lines, but 'Frames: {n_frames}' was declared",
            path, first_data_line + int(scan.frame_lines[n_frames]),
        )
    values, filled = scan.values, scan.frame_lines
    table = values.reshape(n_frames, n_channels)
    finite = np.isfinite(table).all(axis=1)
    if not finite.all():
        frame = int(np.flatnonzero(~finite)[0])
        line = first_data_line + int(filled[frame])
        column = int(np.flatnonzero(~np.isfinite(table[frame]))[0])
        joint, channel = [(n, c) for n, chans in zip(skeleton.names, skeleton.channels, strict=True)
                          for c in chans][column]
        raise BVHError(f"frame {frame}: {channel} of joint {joint!r} is {table[frame, column]}, "
                       "expected a finite number", path, line)
    _check_positions(skeleton, table, path, first_data_line, filled)
    rotations, translations = channels_to_pose(skeleton, table)
    clip_name = name if name is not None else Path(path).stem
    return Clip(skeleton, rotations, translations, fps=1.0 / frame_time, name=clip_name,
                source=path, channel_values=table)


def _check_positions(skeleton: Skeleton, table: np.ndarray, path: str, first_line: int, lines: np.ndarray) -> None:
    """Position channels no farther out than MAX_COORDINATE (as OFFSETs): distances square them."""
    columns = [(name, chan) for name, chans in zip(skeleton.names, skeleton.channels, strict=True) for chan in chans]
    positions = np.flatnonzero([chan in POSITION_CHANNELS for _, chan in columns])
    if positions.size == 0:
        return
    far = np.abs(table[:, positions]) > MAX_COORDINATE
    if far.any():
        frame, k = np.unravel_index(int(np.argmax(far)), far.shape)
        joint, channel = columns[positions[k]]
        raise BVHError(f"frame {frame}: {channel} of joint {joint!r} is {table[frame, positions[k]]:g}, beyond the "
                       f"{MAX_COORDINATE:g} a position may reach", path, first_line + int(lines[frame]))


def channels_to_pose(skeleton: Skeleton, table: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Local quaternions (F, J, 4) and translations (F, J, 3) from a (F, channels) table.

    Joints that share an Euler order are converted together, in one vectorized call.
    """
    n_frames = table.shape[0]
    rotations = np.zeros((n_frames, skeleton.n_joints, 4))
    rotations[..., 3] = 1.0
    translations = np.broadcast_to(skeleton.offsets, (n_frames, skeleton.n_joints, 3)).copy()
    by_order: dict[str, tuple[list[int], list[list[int]]]] = {}
    column = 0
    for j, chans in enumerate(skeleton.channels):
        cols = dict(zip(chans, range(column, column + len(chans)), strict=True))
        column += len(chans)
        for axis, chan in enumerate(POSITION_CHANNELS):
            if chan in cols:
                translations[:, j, axis] = table[:, cols[chan]]
        order = skeleton.rotation_order(j)
        if order:
            joints, columns = by_order.setdefault(order, ([], []))
            joints.append(j)
            columns.append([cols[f"{a}rotation"] for a in order])
    for order, (joints, columns) in by_order.items():
        rotations[:, joints] = quat.from_euler(order, table[:, np.array(columns)])
    return rotations, translations


def pose_to_channels(skeleton: Skeleton, rotations: np.ndarray, translations: np.ndarray) -> np.ndarray:
    """The (F, channels) table for a pose sequence, Euler angles unwrapped to stay continuous,
    turned back to the up axis of the skeleton's files."""
    rotations, translations = file_pose(skeleton, rotations, translations)
    n_frames = rotations.shape[0]
    table = np.empty((n_frames, skeleton.n_channels))
    column = 0
    for j, chans in enumerate(skeleton.channels):
        order = skeleton.rotation_order(j)
        if order:
            full = order + "".join(a for a in "XYZ" if a not in order)
            angles = Rotation.from_quat(rotations[:, j]).as_euler(full, degrees=True)
            if len(order) == 2:
                # (a, b, c) and (a + 180, 180 - b, c + 180) are the same rotation; of the two, keep
                # the one whose third angle, which has no channel, is zero.
                flip = np.abs(angles[:, 2]) > 90.0
                angles[flip] = angles[flip] * [1.0, -1.0, 1.0] + 180.0
            angles = np.unwrap(angles[:, : len(order)], period=360.0, axis=0)
            by_axis = dict(zip(order, angles.T, strict=True))
        for chan in chans:
            if chan in POSITION_CHANNELS:
                table[:, column] = translations[:, j, POSITION_CHANNELS.index(chan)]
            else:
                table[:, column] = by_axis[chan[0]]
            column += 1
    return table


def load_bvh(path: str | os.PathLike[str], name: str | None = None, tags: Iterable[str] = ()) -> Clip:
    """Read a BVH file into a Clip (name defaults to the file's stem)."""
    path = os.fspath(path)
    try:
        data = read_input(path, limit=MAX_BYTES, error=BVHError, what="a BVH clip",
                          hint=" (raise it with mlmg --max-input-mb N)")
    except OSError as exc:
        raise BVHError(f"cannot read the file: {exc.strerror}", path) from None
    clip = parse_bvh(data, path, name)
    clip.tags = tuple(tags)
    return clip


def load_bvhs(paths: Sequence[str | os.PathLike[str]], same_skeleton: bool = True) -> list[Clip]:
    """Read several BVH files; with ``same_skeleton`` they must share one (the first difference is named)."""
    # The number scanner releases the GIL, so threads really do read files side by side.
    with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        clips = list(pool.map(load_bvh, paths))
    if same_skeleton:
        check_same_skeleton(clips)
    return clips


def _format_hierarchy(skeleton: Skeleton) -> list[str]:
    lines = ["HIERARCHY"]

    def num(v: float) -> str:
        return f"{v:.15g}"

    stack: list[tuple[int, bool]] = [(0, False)]  # (joint, closing): depth-first without recursion
    depth = skeleton.depths
    while stack:
        j, closing = stack.pop()
        pad = "\t" * int(depth[j])
        if closing:
            for site in skeleton.end_sites[j]:
                lines.extend([f"{pad}\tEnd Site", f"{pad}\t{{"])
                lines.extend([f"{pad}\t\tOFFSET {' '.join(num(v) for v in site)}", f"{pad}\t}}"])
            lines.append(f"{pad}}}")
            continue
        keyword = "ROOT" if skeleton.parents[j] < 0 else "JOINT"
        lines.append(f"{pad}{keyword} {skeleton.names[j]}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}\tOFFSET {' '.join(num(v) for v in skeleton.offsets[j])}")
        chans = skeleton.channels[j]
        lines.append(f"{pad}\tCHANNELS {len(chans)}{''.join(' ' + c for c in chans)}")
        stack.append((j, True))
        stack.extend((child, False) for child in reversed(skeleton.children(j)))
    return lines


def _file_columns(skeleton: Skeleton) -> np.ndarray:
    """The channel table's columns in the order the hierarchy is written: depth first. A skeleton
    made in code may list a joint after a later sibling's children (a finger added to a hand)."""
    starts = np.cumsum([0] + [len(c) for c in skeleton.channels])
    return np.concatenate([np.arange(starts[j], starts[j + 1]) for j in skeleton.depth_first()]).astype(np.int64)


def format_bvh(clip: Clip) -> str:
    """The BVH text of a clip: its own channel values if it has them, else from its pose; with
    the up axis of the files its skeleton came from."""
    table = clip.channel_values
    if table is None:
        table = pose_to_channels(clip.skeleton, clip.rotations, clip.translations)
    lines = _format_hierarchy(file_skeleton(clip.skeleton))
    table = table[:, _file_columns(clip.skeleton)]
    lines += ["MOTION", f"Frames: {clip.n_frames}", f"Frame Time: {1.0 / clip.fps:.9g}"]
    # 15 significant digits: a number read from a file is written back as the same text (whatever
    # the scanner did with its last bit), and angles from quaternions keep ~1e-15 of their value.
    row = " ".join(["%.15g"] * table.shape[1])
    lines += [row % tuple(r) for r in table.tolist()]
    return "\n".join(lines) + "\n"


def save_bvh(clip: Clip, path: str | os.PathLike[str]) -> None:
    """Write a clip as BVH with its skeleton's joint order, channel layout and Euler orders."""
    atomic_write_bytes(path, format_bvh(clip).encode("utf-8"))
