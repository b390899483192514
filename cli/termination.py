"""SIGTERM as an exception: :class:`Terminated`, raised where the process is, so that
``finally`` blocks remove temporary files before it exits with :data:`EXIT_TERMINATED`.

Its own module, so that every process shares one class: the command that installs the
handler, the batch's workers, and a copy of ``cli/main.py`` run as ``__main__`` (``python
-m sketchanim.cli.main``) or re-run as ``__mp_main__`` in a Dask worker. The workers'
fork server imports this, not the CLI.
"""

from __future__ import annotations

import signal

EXIT_TERMINATED = 128 + signal.SIGTERM  # 143


class Terminated(BaseException):
    """SIGTERM, raised where the process is (a BaseException, like KeyboardInterrupt, so
    that no ``except Exception`` swallows it) so that ``finally`` blocks remove temporary
    files before the process exits with status 143."""


def raise_terminated(signum: int, frame: object) -> None:
    """The SIGTERM handler: raise :class:`Terminated` (once; a second SIGTERM kills)."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a second SIGTERM kills at once
    raise Terminated
