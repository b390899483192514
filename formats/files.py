"""The file edges of every format: reading an input with its errors naming the file, and
writing an output whole or not at all.

Where an output goes depends on what its path names (``os.stat`` after following
symlinks):

- a regular file or nothing yet: a temporary sibling in the folder of the file finally
  written, then ``os.replace`` onto it, so a failed or interrupted run leaves the old file
  (or none) and no temporary file. A replaced file keeps its permission bits (and, where
  the process may, its owner); a new one gets ``0o666 & ~umask`` as other tools give;
- a symlink: followed, so the link stays and the file it names is replaced as above;
- a character device or a FIFO (``/dev/null``, a pipe made with ``mkfifo``): opened and
  written directly, never renamed over (a rename would replace the device node itself);
- standard output (:func:`stdout_target`): the bytes are copied there.

A library that writes by file name (usd-core) gets a temporary path from
:func:`atomic_target`; for a device, a FIFO or standard output that path lies in a private
temporary folder and its bytes are copied to the destination afterwards. A temporary
sibling is hidden (``.out.bvh.k2j4x.part``) and, unless a library needs the real suffix to
pick its format, ends in ``.part``, so that no tool watching the folder for ``*.usdc`` or
``*.bvh`` takes it for an output. It is made with SIGINT and SIGTERM held back, so an
interrupt cannot fall between making it and arranging its removal.

Inputs (:func:`read_input`) are read only within :class:`~sketchanim.engine.limits.Limits`'
file size, from a regular file or a pipe: a character device (``/dev/zero``, a terminal)
is refused before anything is read.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import secrets
import shutil
import signal
import stat
import sys
import tempfile
import threading
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, TypeVar

from sketchanim.engine.errors import InputError, OutputError
from sketchanim.engine.limits import DEFAULT_LIMITS, Limits, check_limit

T = TypeVar("T")

STDOUT_NAME = "<stdout>"  # how errors name standard output
#: The largest magnitude a coordinate (metres), angle (degrees) or scale factor read from a
#: character file may have: far beyond any real rig (10⁶ km), yet small enough that squared
#: lengths and products of transforms stay finite in float64 (no overflow to infinity).
MAX_MAGNITUDE = 1e9
_READ_CHUNK = 1 << 20


def read_input(
    path: str | os.PathLike[str],
    decode: Callable[[bytes], T],
    *,
    limits: Limits = DEFAULT_LIMITS,
) -> T:
    """Read ``path`` and decode its bytes; every InputError (exit status 3) names the file:
    ``no such file``, ``cannot read: …``, a file larger than ``limits.max_file_bytes``
    (checked before reading it, or while reading a pipe), a character device, or whatever
    ``decode`` finds wrong."""
    where = str(path)
    try:
        with open(path, "rb") as handle:
            data = _read_within(handle, limits)
    except FileNotFoundError:
        raise InputError("no such file", file=where) from None
    except IsADirectoryError:
        raise InputError("is a folder, not a file", file=where) from None
    except OSError as err:
        raise InputError(f"cannot read: {err.strerror}", file=where) from None
    except InputError as err:
        raise err.located(file=where) from None
    try:
        return decode(data)
    except InputError as err:
        raise err.located(file=where) from None


def check_input_file(path: str | os.PathLike[str], limits: Limits = DEFAULT_LIMITS) -> None:
    """Refuse, before a library opens it by name, an input that is not a regular file or is
    larger than ``limits.max_file_bytes`` (InputError naming the file)."""
    where = str(path)
    try:
        info = os.stat(path)
    except (FileNotFoundError, NotADirectoryError):
        raise InputError("no such file", file=where) from None
    except OSError as err:
        raise InputError(f"cannot read: {err.strerror}", file=where) from None
    if stat.S_ISDIR(info.st_mode):
        raise InputError("is a folder, not a file", file=where)
    if not stat.S_ISREG(info.st_mode):
        raise InputError("is not a regular file", file=where)
    check_limit(limits, "max_file_bytes", info.st_size, what="the file")


def _read_within(handle: BinaryIO, limits: Limits) -> bytes:
    """All of ``handle``'s bytes, refusing more than ``limits.max_file_bytes``: a regular
    file by its size before reading, a pipe as the bytes come (and a regular file that
    grows, or says size 0 as /proc does, so too); a device never."""
    info = os.fstat(handle.fileno())
    if stat.S_ISCHR(info.st_mode) or stat.S_ISBLK(info.st_mode):
        raise InputError("is a device, not a file")
    chunks = []
    total = 0
    if stat.S_ISREG(info.st_mode):
        check_limit(limits, "max_file_bytes", info.st_size, what="the file")
        chunks.append(handle.read(info.st_size))
        total = len(chunks[0])
    while chunk := handle.read(_READ_CHUNK):
        total += len(chunk)
        check_limit(limits, "max_file_bytes", total, what="the input")
        chunks.append(chunk)
    return chunks[0] if len(chunks) == 1 else b"".join(chunks)


def same_file(a: str | os.PathLike[str], b: str | os.PathLike[str]) -> bool:
    """Whether ``a`` and ``b`` name one existing file, after following symlinks; two hard
    links to one file are the same file (same device and inode)."""
    try:
        return os.path.samestat(os.stat(a), os.stat(b))
    except (OSError, ValueError):
        return False


def write_atomically(path: str | os.PathLike[str], data: bytes | Iterable[bytes]) -> None:
    """Write ``data`` to ``path``, whole or not at all (see the module docstring for
    symlinks, devices and FIFOs).

    ``data`` is the file's bytes or an iterable of its pieces, written as they come (so a
    writer need not hold a large file in memory; an exception the iterable raises removes
    the temporary file like any other failure).

    Raises :class:`OutputError` (exit status 4) naming the path when its folder does not
    exist, it is a folder, or it cannot be written.
    """
    where = str(path)
    pieces = [data] if isinstance(data, bytes | bytearray | memoryview) else data

    def write(handle: BinaryIO) -> None:
        for piece in pieces:
            handle.write(piece)

    destination = _destination(path)
    if destination.direct:
        _write_direct(destination.path, where, write)
        return
    with _temporary_sibling(destination, where, suffix=".part") as tmp, tmp.open("wb") as handle:
        write(handle)


@contextlib.contextmanager
def atomic_target(path: str | os.PathLike[str], *, suffix: str | None = None) -> Iterator[Path]:
    """A temporary path for a library that writes files by name; its file becomes ``path``
    when the block succeeds and is removed when it fails or is interrupted. OutputError
    (exit status 4) when the output cannot be written.

    A temporary sibling ends in ``suffix`` (default ``path``'s own, for a library that
    picks its format by the suffix; ``".part"`` where the library can be told the format);
    a private one (for a device or FIFO), out of every folder others watch, keeps
    ``path``'s suffix."""
    where = str(path)
    destination = _destination(path)
    if suffix is None:
        suffix = Path(path).suffix
    if destination.direct:
        with _private_file(Path(path).suffix, where) as tmp:
            yield tmp
            _write_direct(destination.path, where, lambda handle: _copy_file(tmp, handle))
        return
    with _temporary_sibling(destination, where, suffix=suffix) as tmp:
        yield tmp


@contextlib.contextmanager
def stdout_target(suffix: str) -> Iterator[Path]:
    """A temporary path (named ``output<suffix>``, in a private folder) whose file's bytes
    are copied to standard output when the block succeeds; the folder is removed either
    way. ``suffix`` is what the writer picks its format by (``.usda``)."""
    with _private_file(suffix, STDOUT_NAME) as tmp:
        yield tmp
        _copy_to_stdout(tmp)


@dataclass(frozen=True)
class _Destination:
    """The file an output path finally names: ``path`` with its symlinks resolved;
    ``direct`` for a character device or FIFO; ``existing`` the stat of a regular file it
    replaces (None for a new file)."""

    path: Path
    direct: bool = False
    existing: os.stat_result | None = None


def _destination(path: str | os.PathLike[str]) -> _Destination:
    where = str(path)
    try:
        # The kernel follows the links, /proc's fd links (/dev/stdout on a pipe) included.
        info = os.stat(path)
    except (FileNotFoundError, NotADirectoryError):
        # A dangling symlink creates the file it names, so that file's folder must exist.
        resolved = Path(os.path.realpath(path))
        folder = resolved.parent if os.path.islink(path) else _folder_of(Path(path))
        if not folder.is_dir():
            what = "is not a folder" if folder.exists() else "does not exist"
            raise OutputError(
                f"cannot write output: folder {str(folder)!r} {what}", file=where
            ) from None
        return _Destination(resolved)
    except OSError as err:
        raise OutputError(f"cannot write output: {err.strerror}", file=where) from None
    mode = info.st_mode
    if stat.S_ISCHR(mode) or stat.S_ISFIFO(mode):
        return _Destination(Path(path), direct=True)
    if stat.S_ISREG(mode):
        # The file the links name, so that its temporary sibling shares its folder.
        return _Destination(Path(os.path.realpath(path)), existing=info)
    if stat.S_ISDIR(mode):
        what = "it is a folder"
    elif stat.S_ISBLK(mode):
        what = "it is a block device; sketchanim writes files, character devices and FIFOs"
    else:
        what = "it is not a file, a character device or a FIFO"
    raise OutputError(f"cannot write output: {what}", file=where)


def _folder_of(path: Path) -> Path:
    return path.parent if str(path.parent) else Path(".")


@contextlib.contextmanager
def _temporary_sibling(destination: _Destination, where: str, *, suffix: str) -> Iterator[Path]:
    """A new temporary file beside ``destination.path`` with the permissions the output
    will have; renamed onto it after the block, removed if the block raises anything
    (an error, KeyboardInterrupt, the CLI's SIGTERM exception)."""
    target = destination.path
    with _signals_held():
        # Named before it exists, so the finally removes it whenever an exception comes:
        # the signals are held back only in this thread, and a signal another thread
        # takes (numpy's, usd-core's) runs its Python handler here between any two
        # bytecodes, even right after the file is made.
        made: list[Path] = []
        try:
            _make_sibling(target, suffix, made, where)
            tmp = made[-1]
            with _signals_released():
                yield tmp
            _give_permissions(tmp, destination.existing)
            os.replace(tmp, target)
        except OSError as err:
            raise OutputError(_write_failure(err, target.parent), file=where) from None
        finally:
            for path in made:
                with contextlib.suppress(FileNotFoundError, NotADirectoryError):
                    os.unlink(path)


def _make_sibling(target: Path, suffix: str, made: list[Path], where: str) -> None:
    """Create an empty hidden file ``.<name>.<8 random characters><suffix>`` beside
    ``target`` (mode 0600, as ``tempfile.mkstemp`` makes it), its path appended to
    ``made`` before it is created and taken out again if it is not."""
    for _ in range(_NAME_ATTEMPTS):
        candidate = target.parent / f".{target.name}.{secrets.token_hex(4)}{suffix}"
        made.append(candidate)
        try:
            os.close(os.open(candidate, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
            return
        except FileExistsError:
            made.pop()  # another file's name: not ours to remove
        except OSError as err:
            made.pop()
            raise OutputError(f"cannot write output: {err.strerror}", file=where) from None
    raise OutputError("cannot write output: no free temporary file name", file=where)


def _write_failure(err: OSError, folder: Path) -> str:
    """The one line saying why an output could not be written."""
    if err.errno in (errno.ENOENT, errno.ENOTDIR) and not folder.is_dir():
        return f"cannot write output: folder {str(folder)!r} vanished during the write"
    return f"cannot write output: {err.strerror or err}"


_HELD = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """SIGINT and SIGTERM held back (delivered when the block ends), so that a temporary
    file is never made without the ``finally`` that removes it being in place. Only the
    main thread runs Python's signal handlers; elsewhere this does nothing."""
    mask = getattr(signal, "pthread_sigmask", None)
    if mask is None or threading.current_thread() is not threading.main_thread():
        yield
        return
    old = mask(signal.SIG_BLOCK, _HELD)
    try:
        yield
    finally:
        mask(signal.SIG_SETMASK, old)


@contextlib.contextmanager
def _signals_released() -> Iterator[None]:
    """Within :func:`_signals_held`, the signals delivered again (the long write itself
    stays interruptible), held back once more for the rename and cleanup."""
    mask = getattr(signal, "pthread_sigmask", None)
    if mask is None or threading.current_thread() is not threading.main_thread():
        yield
        return
    mask(signal.SIG_UNBLOCK, _HELD)
    try:
        yield
    finally:
        mask(signal.SIG_BLOCK, _HELD)


#: How many random names :func:`_make_sibling` tries before it gives up.
_NAME_ATTEMPTS = 100
#: The random part of a temporary sibling's name (8 characters, as ``tempfile.mkstemp``'s).
_RANDOM = r"[a-z0-9_]{8}"


def remove_temporaries(path: str | os.PathLike[str]) -> list[Path]:
    """Remove what a writer of ``path`` killed outright (SIGKILL, a lost machine) left: its
    temporary siblings ``.<name>.<random>.part`` and ``.<name>.<random><suffix>``; returns
    the files removed. Only for when no writer of ``path`` is running (``batch`` calls it
    after its workers stopped)."""
    return remove_temporaries_of([path])


def remove_temporaries_of(paths: Iterable[str | os.PathLike[str]]) -> list[Path]:
    """:func:`remove_temporaries` for each of ``paths``, each folder listed once (a batch's
    outputs share a few folders: listing one per output is quadratic)."""
    wanted: dict[Path, set[tuple[str, str]]] = {}
    for path in paths:
        target = Path(os.path.realpath(path))
        names = wanted.setdefault(target.parent, set())
        names.update((target.name, suffix) for suffix in (".part", Path(path).suffix) if suffix)
    removed = []
    for folder, names in wanted.items():
        removed += _remove_where(folder, names.__contains__)
    return removed


#: A temporary file's name: ``.<name>.<random><suffix>``, the suffix one dot and no other.
_TEMPORARY = re.compile(rf"\.(?P<name>.+)\.{_RANDOM}(?P<suffix>\.[^.]+)")


def _temporary_of(name: str) -> tuple[str, str] | None:
    """The (output name, suffix) ``name`` is a temporary of, or None."""
    match = _TEMPORARY.fullmatch(name)
    return None if match is None else (match["name"], match["suffix"])


def remove_temporaries_in(folder: str | os.PathLike[str]) -> list[Path]:
    """:func:`remove_temporaries` for every file of ``folder`` (a USD output's textures)."""
    return _remove_where(Path(folder), lambda of: True)


def _remove_where(folder: Path, is_ours: Callable[[tuple[str, str]], bool]) -> list[Path]:
    """Remove the temporary files of ``folder`` whose (output name, suffix) ``is_ours``."""
    removed = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return []
    for entry in entries:
        of = _temporary_of(entry.name)
        if of is not None and is_ours(of) and entry.is_file(follow_symlinks=False):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(entry.path)
                removed.append(Path(entry.path))
    return removed


def _give_permissions(tmp: Path, existing: os.stat_result | None) -> None:
    """The replaced file's owner and mode bits, or a new file's ``0o666 & ~umask``. Applied
    after the write because a library may itself replace the file it was given."""
    if existing is None:
        os.chmod(tmp, 0o666 & ~_umask())
        return
    if (existing.st_uid, existing.st_gid) != (os.geteuid(), os.getegid()):
        # Only root (or a member of the file's group) may do this; others keep their own.
        with contextlib.suppress(OSError):
            os.chown(tmp, existing.st_uid, existing.st_gid)
    os.chmod(tmp, stat.S_IMODE(existing.st_mode))


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def private_folder(where: str) -> Iterator[Path]:
    """A new private temporary folder, removed with everything in it however the block
    ends (an OSError inside is an OutputError naming ``where``, the output)."""
    with _signals_held():
        try:
            folder = tempfile.mkdtemp(prefix="sketchanim-")
        except OSError as err:
            raise OutputError(
                f"cannot write output: no temporary folder: {err.strerror}", file=where
            ) from None
        try:
            with _signals_released():
                yield Path(folder)
        except OSError as err:
            raise OutputError(f"cannot write output: {err.strerror}", file=where) from None
        finally:
            shutil.rmtree(folder, ignore_errors=True)


@contextlib.contextmanager
def _private_file(suffix: str, where: str) -> Iterator[Path]:
    """A path in a new private temporary folder, removed with the folder however the block
    ends."""
    with private_folder(where) as folder:
        yield folder / f"output{suffix}"


def _write_direct(path: Path, where: str, write: Callable[[BinaryIO], object]) -> None:
    """Open an existing character device or FIFO for writing (no create, no truncate, no
    rename) and hand it to ``write``. Opening a FIFO waits for its reader."""
    try:
        fd = os.open(path, os.O_WRONLY | getattr(os, "O_NOCTTY", 0))
        with os.fdopen(fd, "wb") as handle:
            write(handle)
    except OSError as err:
        raise OutputError(f"cannot write output: {err.strerror}", file=where) from None


def _copy_file(source: Path, handle: BinaryIO) -> None:
    with source.open("rb") as src:
        shutil.copyfileobj(src, handle)


def _copy_to_stdout(source: Path) -> None:
    sys.stdout.flush()
    out = sys.stdout.buffer
    try:
        _copy_file(source, out)
        out.flush()
    except BrokenPipeError:
        # The reader left (``| head``). Point stdout at the null device so the interpreter's
        # final flush does not report the same broken pipe again (the recipe of Python's
        # signal docs, "Note on SIGPIPE").
        with contextlib.suppress(OSError, ValueError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        raise OutputError("cannot write output: Broken pipe", file=STDOUT_NAME) from None
    except OSError as err:
        raise OutputError(f"cannot write output: {err.strerror}", file=STDOUT_NAME) from None
