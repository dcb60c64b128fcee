"""Writing a user's files safely: each file is either the old one or the whole new one, a set of
files written together lands as a unit, and targets are checked before long work starts.

Inputs are read only from regular files, checked before they are opened: a FIFO would block the
open forever and a device such as /dev/zero never ends (see ``open_input``).

Temporary files are named ``.NAME.PID.RANDOM.tmp`` beside their target, so the next write to a
target can tell the leftovers of a killed process (its PID is gone) from a live writer's. A set
of files is committed through a journal (``.NAME.pair``) that lists the finished temporaries:
if a kill comes between the renames, the next write to the same target rolls them forward. Both
are matched by name letter for letter and acted on only when they are this user's regular files
in the target's folder, so a file planted there cannot make a write move or delete another.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import stat
import tempfile
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO

from mlmg.errors import LocatedError, OutputError
from mlmg.names import plain, shortened

_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))


def _not_regular(mode: int) -> str | None:
    """What a file of this mode is, if it is not a regular file (None if it is)."""
    if stat.S_ISREG(mode):
        return None
    return next((kind for test, kind in _KINDS if test(mode)), "not a regular file")


def open_input(path: str | os.PathLike[str], *, error: type[LocatedError], what: str) -> BinaryIO:
    """``path`` opened for reading, if it is a regular file (after links), else ``error``.

    The kind is checked before the open (opening a FIFO blocks until a writer comes; some devices
    act when opened), the open does not block, and the descriptor is checked again: a file
    swapped for another between the two is refused too. Other OSErrors (no such file, no
    permission) are the caller's to word."""
    text = os.fspath(path)
    kind = _not_regular(os.stat(text).st_mode)
    if kind is None:
        fd = os.open(text, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY | os.O_CLOEXEC)
        kind = _not_regular(os.fstat(fd).st_mode)
        if kind is None:
            os.set_blocking(fd, True)
            return os.fdopen(fd, "rb")
        os.close(fd)
    raise error(f"{kind}, not a regular file ({what} must be a file on disk)", text)


def read_input(
    path: str | os.PathLike[str], *, limit: int, error: type[LocatedError], what: str, hint: str = ""
) -> bytes:
    """The bytes of a regular file (``open_input``) of at most ``limit`` bytes, else ``error``.

    The size on disk is checked before reading, and the read stops one byte past the limit (a
    file that grows while it is read is refused, not read whole)."""
    with open_input(path, error=error, what=what) as fh:
        size = os.fstat(fh.fileno()).st_size
        data = b"" if size > limit else fh.read(size + 1)  # one byte more shows a file that grew
        if len(data) > size:
            data += fh.read(limit + 1 - len(data))
    if size > limit or len(data) > limit:
        amount = f"{limit / 2**20:g} MiB" if limit >= 2**20 else f"{limit:,} bytes"
        raise error(f"the file is over the limit of {amount}{hint}", os.fspath(path))
    return data

# what a temporary's name adds to its target's: ".", ".PID" (up to 7 digits: Linux' pid_max is 2**22),
# ".RANDOM" (mkstemp's 8 letters) and ".tmp"
_TEMP_EXTRA = len(".") + len(".1234567") + len(".abcdefgh") + len(".tmp")
_TEMP_MIDDLE = re.compile(r"(\d{1,7})\.[a-z0-9_]+")  # PID.RANDOM of a temporary's name
_MAX_JOURNAL_BYTES = 1 << 16  # a journal lists a few names


def check_writable(
    path: str | os.PathLike[str], *, force: bool = False, inputs: Iterable[str | os.PathLike[str]] = ()
) -> Path:
    """Refuse, before any work, an output that could not be written, that is read-only, that is
    not a regular file, or that is one of the command's ``inputs`` (the same file, whatever link
    or spelling leads to it).

    A read-only file (no write bit, whoever runs mlmg, root included) is only replaced with ``force``:
    its mode says the user meant to keep it. Every name the write makes (the file, its temporary,
    a pair's journal) must fit the folder's limit on a name's length."""
    text = os.fspath(path)
    if not text.strip():
        raise OutputError("the output path is empty")
    if text.endswith(("/", os.sep)):
        raise OutputError("ends with '/', so it names a folder: give a file name", text)
    target = Path(text)
    folder = target.parent
    if target.is_dir():
        raise OutputError("is a directory, not a file to write", target)
    if not folder.is_dir():
        raise OutputError(f"the folder {folder} does not exist", target)
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"the folder {folder} is not writable", target)
    _check_name_lengths(target)
    try:
        info = target.stat()
    except FileNotFoundError:
        return target
    except OSError as exc:
        raise OutputError(f"cannot look at the file: {exc.strerror}", target) from None
    if not stat.S_ISREG(info.st_mode):
        raise OutputError("is not a regular file (a device, a FIFO or a socket): only files are replaced", target)
    for given in inputs:
        with contextlib.suppress(OSError):
            if os.path.samefile(target, given):
                same = "" if os.fspath(given) == text else f" ({os.fspath(given)})"
                raise OutputError(f"is an input of this command{same}: write the output elsewhere", target)
    if not info.st_mode & 0o222 and not force:
        raise OutputError("the file is read-only; pass --force to replace it", target)
    return target


def _check_name_lengths(target: Path) -> None:
    """The longest name a write of ``target`` makes beside it, its temporary (longer than the
    file and its journal), fits the folder's limit: ENAMETOOLONG would otherwise come after the
    work, or from the second file of a pair."""
    try:
        most = os.pathconf(target.parent, "PC_NAME_MAX")
    except (OSError, ValueError):
        most = 255
    size = len(target.name.encode(errors="surrogateescape"))
    if size + _TEMP_EXTRA > most:
        raise OutputError(f"the name is too long: {size} bytes, and mlmg writes its temporary beside it with "
                          f"{_TEMP_EXTRA} more, where the folder takes names up to {most}", target)  # fmt: skip


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes, *, sync: bool = True) -> None:
    """Write one file so that it is either the old one or the whole new one, never half
    (``sync=False``: not synced to disk, for caches that a lost file only costs a recomputation)."""
    atomic_write_files({path: data}, sync=sync)


def atomic_write_files(files: Mapping[str | os.PathLike[str], bytes], *, sync: bool = True) -> None:
    """Write several files as a unit: all the new ones, or (if a write fails) all the old ones.

    Every file is written to a temporary beside it and synced first; the renames happen only when
    all are complete, under a journal that lets the next write finish them after a kill."""
    targets = [Path(p) for p in files]
    if not targets:
        return
    journal = _journal(targets[0])
    for target in targets:
        _recover(_journal(target), targets)
        _remove_orphans(target)
    temps: list[str] = []
    try:
        for target, data in zip(targets, files.values(), strict=True):
            temps.append(_write_temp(target, data, sync))
        if len(targets) > 1:
            record = [[tmp, str(target)] for tmp, target in zip(temps, targets, strict=True)]
            _write_synced(journal, json.dumps(record).encode())
        for tmp, target in zip(temps, targets, strict=True):
            os.replace(tmp, target)
        if len(targets) > 1:
            journal.unlink()
    except OSError as exc:
        for tmp in temps:
            _unlink_quietly(tmp)
        _unlink_quietly(journal)
        failed = _target_of(exc.filename, targets)
        raise OutputError(f"cannot write: {exc.strerror or exc}", failed) from None
    except BaseException:
        for tmp in temps:
            _unlink_quietly(tmp)
        _unlink_quietly(journal)
        raise


def _target_of(filename: str | None, targets: list[Path]) -> Path:
    """The user's file an OSError is about (its temporary's name means nothing to them)."""
    for target in targets:
        if filename is not None and Path(filename).name.startswith(f".{target.name}.") and (
            Path(filename).parent == target.parent
        ):
            return target
    return Path(filename) if filename else targets[0]


def _journal(target: Path) -> Path:
    return target.with_name(f".{target.name}.pair")


def _write_temp(target: Path, data: bytes, sync: bool) -> str:
    with _temporary(target) as (fh, tmp):
        fh.write(data)
        if sync:
            fh.flush()
            os.fsync(fh.fileno())
    return tmp


@contextmanager
def _temporary(target: Path) -> Iterator[tuple[BinaryIO, str]]:
    """An open temporary beside ``target``, named after this process, removed if the block fails."""
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.{os.getpid()}.", suffix=".tmp", dir=target.parent or ".")
    try:
        os.fchmod(fd, _default_mode())  # mkstemp makes 0600; a written file should look like any other
        with os.fdopen(fd, "w+b") as fh:
            yield fh, tmp
    except BaseException:
        _unlink_quietly(tmp)
        raise


@contextmanager
def atomic_writer(path: str | os.PathLike[str], *, sync: bool = True) -> Iterator[BinaryIO]:
    """A binary file (readable and seekable too) that replaces ``path`` only when the block ends
    without an error, for files written in steps.

    ``sync=False`` skips the fsync: still whole or absent if the process dies, not if the
    machine does (for caches, where a lost file is only recomputed)."""
    target = Path(path)
    _remove_orphans(target)
    try:
        with _temporary(target) as (fh, tmp):
            yield fh
            if sync:
                fh.flush()
                os.fsync(fh.fileno())
        try:
            os.replace(tmp, target)
        except OSError:
            _unlink_quietly(tmp)
            raise
    except OSError as exc:
        raise OutputError(f"cannot write: {exc.strerror or exc}", _target_of(exc.filename, [target])) from None


def _write_synced(path: Path, data: bytes) -> None:
    with open(path, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def _recover(journal: Path, targets: list[Path]) -> None:
    """Finish the renames of a set whose writer was killed after every temporary was complete.

    The journal must be mlmg's own: a regular file listing [temporary, target] pairs, each
    temporary named as one of its target's, beside it, and a regular file of this user; the
    renames happen in the journal's folder. Anything else is refused, never acted on: whoever can
    write into the folder could otherwise have it move any file over any other."""
    try:
        info = journal.lstat()
    except FileNotFoundError:
        return
    except OSError as exc:
        raise OutputError(f"cannot read the journal {journal.name}: {exc.strerror}", targets[0]) from None
    try:
        for tmp, target in _journal_moves(journal, info, targets):
            if tmp.exists():
                os.replace(tmp, target)
        _unlink_quietly(journal)
    except OSError as exc:
        raise OutputError(f"cannot finish the last write's renames: {exc.strerror or exc}", targets[0]) from None


def _journal_moves(journal: Path, info: os.stat_result, targets: list[Path]) -> list[tuple[Path, Path]]:
    """The renames a journal asks for, each checked; an OutputError naming the journal if any is not mlmg's."""

    def refuse(why: str) -> OutputError:
        return OutputError(f"{journal.name} beside it is not a journal mlmg wrote ({why}); remove it if no mlmg "
                           "is writing here", targets[0])  # fmt: skip

    if not stat.S_ISREG(info.st_mode) or info.st_size > _MAX_JOURNAL_BYTES:
        raise refuse("not a small regular file")
    try:
        record = json.loads(journal.read_bytes())
    except (OSError, ValueError):
        raise refuse("not JSON") from None
    if not isinstance(record, list) or not all(
        isinstance(e, list) and len(e) == 2 and all(isinstance(x, str) for x in e) for e in record
    ):
        raise refuse("not a list of [temporary, target] pairs")
    moves = []
    for tmp_text, target_text in record:
        tmp, named = Path(tmp_text), Path(target_text)
        if named.parent != tmp.parent or _orphan_pid(tmp.name, named.name) is None or named.name in ("", ".", ".."):
            raise refuse(f"it names {_shown(tmp_text)} -> {_shown(target_text)}")
        moves.append((journal.parent / tmp.name, journal.parent / named.name))  # in its own folder, whatever it says
    for tmp, _ in moves:
        with contextlib.suppress(FileNotFoundError):
            if not _ours(tmp.lstat()):
                raise refuse(f"{_shown(tmp.name)} is not a file this user made")
    return moves


def _shown(text: str) -> str:
    """A name from a journal, short and with nothing a terminal would act on."""
    return plain(shortened(text, 60))


def _ours(info: os.stat_result) -> bool:
    """A regular file (not a link, a folder or a device) owned by the user running mlmg."""
    return stat.S_ISREG(info.st_mode) and info.st_uid == os.geteuid()


def _orphan_pid(name: str, target_name: str) -> int | None:
    """The writer's PID if ``name`` is a temporary of ``target_name`` by mlmg's pattern, else None
    (matched as text: a target named ``[ab].bvh`` is no pattern)."""
    prefix = f".{target_name}."
    if not (name.startswith(prefix) and name.endswith(".tmp")):
        return None
    match = _TEMP_MIDDLE.fullmatch(name[len(prefix) : -len(".tmp")])
    return int(match[1]) if match else None


def _remove_orphans(target: Path) -> None:
    """Delete temporaries of ``target`` left by processes that no longer run: regular files of
    this user whose names are the target's temporaries, letter for letter."""
    folder = target.parent if str(target.parent) else Path(".")
    try:
        entries = os.scandir(folder)
    except OSError:  # no folder to clean: the write itself says why it fails
        return
    with entries:
        for entry in entries:
            pid = _orphan_pid(entry.name, target.name)
            if pid is None or _alive(pid):
                continue
            with contextlib.suppress(FileNotFoundError):
                if _ours(entry.stat(follow_symlinks=False)):
                    _unlink_quietly(entry.path)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)  # signal 0 only asks whether the process exists
    except ProcessLookupError:
        return False
    except PermissionError:  # it exists, under another user
        return True
    return True


def _unlink_quietly(path: str | os.PathLike[str]) -> None:
    with contextlib.suppress(FileNotFoundError):
        os.unlink(path)


def _default_mode() -> int:
    """0666 less the process umask: the mode ``open()`` would have given a new file."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask
