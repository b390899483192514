"""Opening a USD file in a child process first, so that a file usd-core cannot survive is
refused with one line instead of ending sketchanim.

usd-core's crate (binary ``.usdc``, and the ``.usdc`` inside a ``.usdz``) reader trusts
the counts and offsets it reads: a corrupted one can make it fault (SIGSEGV) or allocate
what the count declares (gigabytes for a file of kilobytes) before it notices that the
file holds less. Neither can be caught in the process that suffers it, and no check short
of reimplementing the crate format can foresee them. So before sketchanim's own process
touches such a file, a child Python (``python -m sketchanim.formats.usd_isolation``, a new
interpreter: a fork of a process that has run usd-core's worker threads could deadlock)
opens the stage the way :func:`.usd_stage.open_stage` does and flattens it, which reads
every value the reader and the writer read. usd-core's plugins loaded, its address space
is capped at its size then plus :func:`memory_budget`, on one worker thread (so that the
cap does not depend on the machine's cores). When the child is killed by a signal or runs
out of that memory, the file is refused (InputError, exit status 3); otherwise the caller
opens it itself and meets whatever else is wrong with the file (its own errors, with
their own messages).

A text layer (``#usda``) that composes nothing (no ``@asset@`` path in it) is parsed by
usd-core's text parser, which fails cleanly, and is opened directly. A file that survived
is remembered by its real path, size and modification time, so the writer, opening the
same character again, does not ask twice.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

from sketchanim.engine.errors import InputError
from sketchanim.engine.limits import Limits

#: The memory a child may take beyond what it has when usd-core's plugins are loaded: room
#: for the largest real characters' stages (the shared rigs take about 130 MiB), not for
#: an allocation a corrupted count declares.
BASE_BUDGET = 512 << 20
#: And per byte of the file: a crate's compressed arrays expand to a few times their size.
BUDGET_PER_BYTE = 16
#: The child's exit status when usd-core ran out of its memory.
_OUT_OF_MEMORY = 75
_TEXT_MAGIC = b"#usda"
_CHUNK = 1 << 20
#: Files that opened and flattened in a child: (real path, size, modification time).
_SURVIVED: set[tuple[str, int, int]] = set()


def memory_budget(size: int) -> int:
    """The bytes a child opening a file of ``size`` bytes may allocate."""
    return BASE_BUDGET + BUDGET_PER_BYTE * size


def check_survivable(path: Path, limits: Limits) -> None:
    """Refuse ``path`` (InputError, without the file's name: the caller locates it) when
    usd-core dies or runs out of memory opening and flattening it in a child process.
    ``path`` has passed :func:`.files.check_input_file`."""
    stat = os.stat(path)
    key = (os.path.realpath(path), stat.st_size, stat.st_mtime_ns)
    if key in _SURVIVED or _self_contained_text(path):
        return
    budget = memory_budget(stat.st_size)
    command = [sys.executable, "-m", __name__, os.fspath(path), str(budget)]
    command.append(json.dumps(dataclasses.asdict(limits)))
    environment = {**os.environ, "PXR_WORK_THREAD_LIMIT": "1"}
    code = subprocess.run(
        command,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=environment,
        check=False,
    ).returncode
    if code == _OUT_OF_MEMORY:
        raise InputError(
            f"usd-core runs out of memory reading it (more than {budget >> 20} MiB for a file "
            f"of {_size(stat.st_size)}): a count in the file asks for more than it holds"
        )
    if code < 0:
        name = signal.Signals(-code).name if -code in signal.valid_signals() else str(-code)
        raise InputError(f"usd-core crashed reading it ({name}): the file is corrupt")
    _SURVIVED.add(key)


def _self_contained_text(path: Path) -> bool:
    """A text layer without one ``@`` (the quote of every asset path a layer composes)."""
    try:
        with open(path, "rb") as handle:
            if handle.read(len(_TEXT_MAGIC)) != _TEXT_MAGIC:
                return False
            while chunk := handle.read(_CHUNK):
                if b"@" in chunk:
                    return False
    except OSError:
        return False  # the child meets the same error and survives it; the caller reports it
    return True


def _size(size: int) -> str:
    return f"{size >> 20} MiB" if size >= 1 << 20 else f"{size} bytes"


def _open_and_flatten(path: str, budget: int, limits: Limits) -> int:
    """The child: open ``path`` as the reader does and flatten it within ``budget`` bytes
    more than the process has once usd-core's plugins are loaded. Exit status 0 whatever
    else goes wrong (the parent meets it), :data:`_OUT_OF_MEMORY` when memory runs out."""
    import resource

    from pxr import Sdf, Usd, UsdGeom, UsdShade, UsdSkel  # noqa: F401 - their plugins

    from .usd_stage import open_stage, pxr_message

    for extension in ("usda", "usdc", "usdz"):
        Sdf.FileFormat.FindByExtension(extension)
    Usd.Stage.Open(Sdf.Layer.CreateAnonymous(".usda")).Flatten()
    start = _address_space()
    if start:  # where the process's size cannot be read, only the signals are caught
        resource.setrlimit(resource.RLIMIT_AS, (start + budget, start + budget))
    try:
        open_stage(Path(path), limits, isolated=False).Flatten()
    except MemoryError:
        return _OUT_OF_MEMORY
    except InputError as err:
        return _OUT_OF_MEMORY if "bad_alloc" in err.message else 0
    except Exception as err:  # noqa: BLE001 - the parent, opening it itself, reports it
        return _OUT_OF_MEMORY if "bad_alloc" in pxr_message(err) else 0
    return 0


def _address_space() -> int:
    """This process's virtual memory size in bytes (``VmSize``; 0 where there is no
    ``/proc``)."""
    try:
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("VmSize:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(_open_and_flatten(sys.argv[1], int(sys.argv[2]), Limits(**json.loads(sys.argv[3]))))
