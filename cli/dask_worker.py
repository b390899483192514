"""A Dask worker preload for sketchanim jobs (``distributed.worker.preload``, or
``dask worker --preload sketchanim.cli.dask_worker``): as the worker starts, the
conversion code is imported in a background thread, while the worker registers with its
scheduler and waits for its first task, instead of in that task.

A worker's first conversion imports numpy, scipy and the readers and writers: 0.3 s on
this 2-core machine, when registering takes 0.1-0.2 s of mostly waiting (the nanny looks
for the worker's first message every 50 ms, then the client connects and submits). A
``--dask`` batch's workers load this module; a cluster someone else runs may (see
docs/batch.md). A task waits for the imports under way (:func:`wait_until_warm`): two
threads importing the same modules could each hold a lock the other wants. Without the
preload nothing is started and nothing waits.

This module imports only the standard library (and :mod:`.termination`, which does too):
the fork server a ``--dask`` cluster's workers come from imports it before Dask starts
them.
"""

from __future__ import annotations

import contextlib
import importlib
import signal
import sys
import threading
from typing import Any

from .termination import raise_terminated

#: What every conversion imports before its first step (the JSON and glTF readers and
#: writers are the common case; others are imported by the job that needs them, as a
#: bounce's interpolators are).
WARM_UP = (
    "sketchanim.cli.convert",
    "sketchanim.formats.strokes_json",
    "sketchanim.formats.gltf",
)

_lock = threading.Lock()
_warm_up: threading.Thread | None = None


def dask_setup(worker: Any) -> None:
    """Dask's preload hook, called as the worker starts: :func:`start_warm_up`, after
    :func:`drop_the_batch_s_handlers`."""
    drop_the_batch_s_handlers()
    start_warm_up()


def drop_the_batch_s_handlers() -> None:
    """Give SIGTERM back its default in a worker forked from the batch process itself (the
    ``fork`` start method, which a user's Dask configuration may name): the batch's handler
    (:func:`.termination.raise_terminated`, its own clean-up on the way out) would have the
    worker's event loop fail with a traceback where a nanny stopping it only wants it
    gone, as a worker started any other way is. Another handler, a ``dask worker``'s own,
    is left as it is."""
    is_main = threading.current_thread() is threading.main_thread()
    if is_main and signal.getsignal(signal.SIGTERM) is raise_terminated:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


def start_warm_up() -> None:
    """Start importing :data:`WARM_UP` in a daemon thread (once in a process)."""
    global _warm_up
    with _lock:
        if _warm_up is None:
            _warm_up = threading.Thread(
                target=_import_warm_up, name="sketchanim-warm-up", daemon=True
            )
            _warm_up.start()


def wait_until_warm() -> tuple[str, ...]:
    """Wait for the warm-up's imports to end (not at all if none was started); the
    modules of :data:`WARM_UP` this process has imported."""
    thread = _warm_up
    if thread is not None:
        thread.join()
    return tuple(name for name in WARM_UP if name in sys.modules)


def _import_warm_up() -> None:
    for name in WARM_UP:
        # A module that cannot be imported fails the job that needs it, which reports it
        # (run_job never raises); here it only ends the warm-up.
        with contextlib.suppress(Exception):
            importlib.import_module(name)
    with contextlib.suppress(Exception):
        from .batch_runner import sketchanim_version

        sketchanim_version()  # (importlib.metadata and a search of the installed packages)
