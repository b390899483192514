"""The file edges of every format: reading an input with its errors naming the file, and
writing an output whole or not at all (a temporary file in the target folder, then a
rename, so a failed run never leaves a partial file behind)."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TypeVar

from sketchanim.engine.errors import InputError, OutputError

T = TypeVar("T")


def read_input(path: str | os.PathLike[str], decode: Callable[[bytes], T]) -> T:
    """Read ``path`` and decode its bytes; every InputError (exit status 3) names the file:
    ``no such file``, ``cannot read: …``, or whatever ``decode`` finds wrong."""
    where = str(path)
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        raise InputError("no such file", file=where) from None
    except IsADirectoryError:
        raise InputError("is a folder, not a file", file=where) from None
    except OSError as err:
        raise InputError(f"cannot read: {err.strerror}", file=where) from None
    try:
        return decode(data)
    except InputError as err:
        raise err.located(file=where) from None


def write_atomically(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary sibling and ``os.replace``.

    Raises :class:`OutputError` (exit status 4) naming the path when the folder does not
    exist or cannot be written.
    """
    target = Path(path)
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        raise OutputError(
            f"cannot write output: folder {str(folder)!r} does not exist", file=str(path)
        )
    if target.is_dir():
        raise OutputError("cannot write output: it is a folder", file=str(path))
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".part", dir=folder)
    except OSError as err:
        raise OutputError(f"cannot write output: {err.strerror}", file=str(path)) from None
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
        os.chmod(tmp, 0o644 & ~_umask())
        os.replace(tmp, target)
    except OSError as err:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise OutputError(f"cannot write output: {err.strerror}", file=str(path)) from None


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_target(path: str | os.PathLike[str]) -> Iterator[Path]:
    """A temporary sibling of ``path`` (same suffix) for a library that writes files by
    name; renamed onto ``path`` when the block succeeds, removed when it fails. OutputError
    (exit status 4) when the folder is missing or unwritable."""
    target = Path(path)
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        raise OutputError(
            f"cannot write output: folder {str(folder)!r} does not exist", file=str(path)
        )
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.stem}.", suffix=target.suffix, dir=folder)
        os.close(fd)
    except OSError as err:
        raise OutputError(f"cannot write output: {err.strerror}", file=str(path)) from None
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o644 & ~_umask())
        os.replace(tmp, target)
    except OSError as err:
        raise OutputError(f"cannot write output: {err.strerror}", file=str(path)) from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
