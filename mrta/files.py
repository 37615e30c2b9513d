"""Reading and writing mrta's files safely: JSON only, atomic writes, clear errors.

Every file mrta writes goes to a temporary file in the same folder and is renamed into place,
so an interrupted write never leaves a half-written file behind. Only regular files are
written or read:

- an output path that is a symbolic link is resolved first: the temporary file is written next
  to the link's real target and renamed onto it, so the link stays a link and its target gets
  the new content;
- an output or input path that is a directory, a FIFO, a device or a socket is refused with a
  ``ValueError`` naming the path and what it is (renaming over ``/dev/null`` would replace the
  device; reading ``/dev/zero`` would never end; opening a FIFO would block);
- an input is read up to :data:`MAX_JSON_BYTES` plus one byte, whatever its size claims.

:func:`check_writable` and :func:`check_writable_dir` check an output path before a long run,
so that a command fails in its first second rather than after the work.
"""

from __future__ import annotations

import json
import os
import stat
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import IO, Any

#: Largest JSON file mrta reads (bytes); larger ones are refused before parsing.
MAX_JSON_BYTES = 512 * 1024 * 1024


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _what(mode: int) -> str | None:
    """What a file of this ``st_mode`` is, in words; None for a regular file."""
    if stat.S_ISREG(mode):
        return None
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def _shown(given: Path, real: Path) -> str:
    """The path as the user gave it, with its real target where a link leads elsewhere."""
    return str(given) if real == Path(os.path.abspath(given)) else f"{given} (-> {real})"


def _nearest_existing(folder: Path) -> tuple[Path, os.stat_result]:
    """The deepest existing ancestor of ``folder`` (``folder`` itself if it exists)."""
    here = folder
    while True:
        try:
            return here, os.stat(here)
        except (FileNotFoundError, NotADirectoryError):
            if here.parent == here:
                raise
            here = here.parent


def _check_folder(folder: Path, given: Path) -> None:
    """``folder`` exists (or can be made) and a file can be created in it; else ValueError."""
    try:
        where, info = _nearest_existing(folder)
    except OSError as exc:
        raise ValueError(f"{given}: cannot write in {folder} ({exc.strerror})") from None
    if not stat.S_ISDIR(info.st_mode):
        what = _what(info.st_mode) or "a file"
        raise ValueError(f"{given}: cannot write there: {where} is {what}, not a folder")
    try:  # the only reliable test (permissions, read-only mounts, /proc): create and remove
        fd, probe = tempfile.mkstemp(prefix=".mrta-probe.", dir=where)
    except OSError as exc:
        raise ValueError(f"{given}: cannot write in {where} ({exc.strerror})") from None
    os.close(fd)
    with suppress(OSError):
        os.unlink(probe)


def resolve_output(path: str | os.PathLike[str]) -> Path:
    """The real file a write to ``path`` lands on: symbolic links resolved.

    Raises ValueError if it exists and is not a regular file (a directory, FIFO, device or
    socket), naming the path and what it is.
    """
    given = Path(path)
    real = Path(os.path.realpath(given))
    try:
        info = os.stat(real)
    except (FileNotFoundError, NotADirectoryError):
        return real  # a new file; its folder is checked when it is written
    except OSError as exc:
        raise ValueError(f"{given}: cannot write ({exc.strerror})") from None
    what = _what(info.st_mode)
    if what is not None:
        raise ValueError(
            f"{_shown(given, real)}: is {what}, not a regular file; mrta writes only regular files"
        )
    return real


def check_writable(path: str | os.PathLike[str]) -> Path:
    """Check, before a long run, that a file can be written at ``path``; returns its real path.

    ValueError (naming the path) if it is a directory, FIFO, device or socket, if a part of its
    folder is a file, or if its folder cannot be created or written (permissions, read-only
    file system, ``/proc``). Nothing is left behind.
    """
    real = resolve_output(path)
    _check_folder(real.parent, Path(path))
    return real


def check_writable_dir(path: str | os.PathLike[str]) -> Path:
    """Check, before a long run, that ``path`` is (or can be made) a folder mrta can write in.

    ValueError (naming the path) if it exists and is not a folder, or if it cannot be created
    or written. Nothing is created. Returns ``path``.
    """
    given = Path(path)
    real = Path(os.path.realpath(given))
    try:
        info = os.stat(real)
    except (FileNotFoundError, NotADirectoryError):
        info = None
    except OSError as exc:
        raise ValueError(f"{given}: cannot write ({exc.strerror})") from None
    if info is not None and not stat.S_ISDIR(info.st_mode):
        what = _what(info.st_mode) or "a file"
        raise ValueError(f"{_shown(given, real)}: is {what}, not a folder")
    _check_folder(real, given)
    return given


@contextmanager
def atomic_path(path: str | os.PathLike[str], suffix: str = ".tmp") -> Iterator[Path]:
    """Yield a temporary path beside the real target of ``path``; on success it is renamed onto
    that target (with the usual file mode), on any error it is removed.

    A symbolic link is followed (the link is kept, its target replaced); a target that is not a
    regular file, or a folder that cannot be made or written, is a ValueError.
    """
    given = Path(path)
    real = resolve_output(given)
    try:
        real.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{real.name}.", suffix=suffix, dir=real.parent)
    except OSError:
        _check_folder(real.parent, given)  # says why, in one line
        raise
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual file mode
        os.replace(tmp, real)
    except BaseException:
        with suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write(
    path: str | os.PathLike[str], write: Callable[[IO[Any]], object], *, binary: bool = False
) -> Path:
    """Call ``write(file)`` on a temporary file beside ``path``, then rename it onto ``path``
    (onto its real target if ``path`` is a symbolic link); returns ``path``."""
    with atomic_path(path) as tmp:
        handle: IO[Any]
        with open(tmp, "wb") if binary else open(tmp, "w", encoding="utf-8") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
    return Path(path)


def write_json(path: str | os.PathLike[str], data: Any, *, indent: int | None = None) -> Path:
    """Write ``data`` as JSON atomically (NaN and infinity are refused)."""
    text = json.dumps(data, indent=indent, allow_nan=False)
    return atomic_write(path, lambda f: f.write(text + "\n"))


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not valid JSON")


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """A JSON object's pairs as a dict; a key given twice is refused (JSON would keep the last)."""
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            text = repr(key) if len(key) <= 80 else repr(key[:77]) + "..."
            raise ValueError(f"duplicate key {text} in one JSON object (mrta refuses ambiguity)")
        out[key] = value
    return out


def _refuse_input(given: Path, mode: int) -> None:
    what = _what(mode)
    if what is not None:
        real = Path(os.path.realpath(given))
        raise ValueError(
            f"{_shown(given, real)}: is {what}, not a regular file; mrta reads only regular files"
        )


def read_bytes(path: str | os.PathLike[str], limit: int | None = None) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes (default :data:`MAX_JSON_BYTES`);
    anything else is a ValueError.

    A directory, FIFO, device or socket is refused before it is read (a FIFO is never opened
    for blocking; a symbolic link to a regular file is fine), and at most ``limit`` + 1 bytes
    are ever read, whatever the file's size claims.
    """
    given = Path(path)
    limit = MAX_JSON_BYTES if limit is None else limit
    try:
        info = os.stat(given)
    except OSError as exc:
        raise ValueError(f"{given}: cannot read ({exc.strerror})") from None
    _refuse_input(given, info.st_mode)
    if info.st_size > limit:
        raise ValueError(f"{given}: {info.st_size} bytes is larger than the {limit} allowed")
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0)
    try:
        fd = os.open(given, flags)
    except OSError as exc:
        raise ValueError(f"{given}: cannot read ({exc.strerror})") from None
    try:
        with os.fdopen(fd, "rb") as handle:
            _refuse_input(given, os.fstat(handle.fileno()).st_mode)  # swapped since the stat?
            data = handle.read(limit + 1)
    except OSError as exc:
        raise ValueError(f"{given}: cannot read ({exc.strerror})") from None
    if len(data) > limit:
        raise ValueError(f"{given}: more than the {limit} bytes allowed")
    return data


def read_json(path: str | os.PathLike[str]) -> Any:
    """Parse a JSON file; any problem (missing, not a regular file, too big, malformed, too deep,
    a duplicate key) is a ValueError naming the file."""
    path = Path(path)
    data = read_bytes(path)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    return loads(text, source=str(path))


def loads(text: str, source: str = "<string>") -> Any:
    """Parse JSON text; malformed, non-standard (NaN), too deeply nested or with a key given
    twice in one object -> ValueError."""
    try:
        return json.loads(text, parse_constant=_no_constant, object_pairs_hook=_unique_keys)
    except json.JSONDecodeError as exc:
        raise ValueError(
            f"{source}: malformed JSON ({exc.msg} at line {exc.lineno} column {exc.colno})"
        ) from None
    except RecursionError:
        raise ValueError(f"{source}: JSON nested too deeply") from None
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from None
