"""Output faults through the real command line (issue 10 item 5): a disk that fills up, a
read-only target, an output folder that vanishes during the write, and SIGINT or SIGTERM
in the middle of a large write. Each is exit status 4 (130, 143 for the signals) with one
line, the temporary file removed and an existing output left as it was. The unit tests of
formats/files.py are in test_output_files.py; these run whole conversions.

A full disk is real here: the child process gets a file size limit (RLIMIT_FSIZE), so its
writes fail in the kernel as they would on a full disk (EFBIG, "File too large"), in
Python's writes and in usd-core's C++ ones alike. In process, ENOSPC, EACCES and EROFS
are raised where the operating system would raise them."""

from __future__ import annotations

import errno
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from conftest import FIXTURES, ROOT
from test_hostile_bvh import assert_refused, run_cli
from test_skinning import key_line_file, write_feature_stage
from test_usd import validation_errors

import sketchanim.formats.files as files_module
import sketchanim.formats.usd as usd_module
from sketchanim.formats.bvh import read_character_bvh
from sketchanim.formats.usd import read_character_usd

pxr = pytest.importorskip("pxr", reason="usd-core is not installed")
from pxr import Usd  # noqa: E402

HUMANOID = FIXTURES / "characters" / "humanoid.glb"
KEYS = FIXTURES / "strokes" / "humanoid_keys.json"
LONG = FIXTURES / "strokes" / "humanoid_5s.json"
SKETCHANIM = (sys.executable, "-m", "sketchanim.cli.main")  # the console script, as a process
FORMATS = ("bvh", "usda", "usdc", "usdz", "glb")
#: What usd-core says when its write fails in the kernel.
USD_WRITE_ERROR = "Error occurred writing file: "


def listing(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def default_sigint() -> None:
    """In the child: SIGINT as a terminal delivers it (a shell starts background jobs with
    SIGINT ignored, and a child would inherit that)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


# a full disk --------------------------------------------------------------------------------

resource = pytest.importorskip("resource", reason="no resource limits on this system")


def file_size_limit(limit: int):
    def limited() -> None:
        default_sigint()
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return limited


@pytest.mark.parametrize("fmt", FORMATS)
def test_a_full_disk_is_exit_4_and_the_old_output_stays(fmt, tmp_path):
    out = tmp_path / f"out.{fmt}"
    out.write_bytes(b"old")
    proc = subprocess.run(
        [*SKETCHANIM, "convert", str(KEYS), "-c", str(HUMANOID), "-o", str(out)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        preexec_fn=file_size_limit(4096),
    )
    said = USD_WRITE_ERROR if fmt.startswith("usd") else ""
    assert proc.returncode == 4, proc.stderr
    assert proc.stderr == f"sketchanim: error: {out}: cannot write output: {said}File too large\n"
    assert listing(tmp_path) == [out.name] and out.read_bytes() == b"old"


def test_a_full_disk_takes_the_textures_written_before_it_with_it(tmp_path):
    """The texture files fit; the main file then fails: the textures and the folder made
    for them go too."""
    rig = write_feature_stage(tmp_path / "in" / "feature.usda")
    strokes = key_line_file(read_character_usd(rig), tmp_path / "keys.json")
    out = tmp_path / "out" / "out.usda"
    out.parent.mkdir()
    proc = subprocess.run(
        [*SKETCHANIM, "convert", str(strokes), "-c", str(rig), "-o", str(out)],
        capture_output=True,
        text=True,
        preexec_fn=file_size_limit(4096),
    )
    assert proc.returncode == 4, proc.stderr
    assert proc.stderr == (
        f"sketchanim: error: {out}: cannot write output: {USD_WRITE_ERROR}File too large\n"
    )
    assert listing(out.parent) == []


class FailingWrites:
    """``Path.open`` for the writers' temporary ``.part`` files, whose writes fail with
    ``errno`` once ``after`` bytes are written; with ``before_failing``, that is done there
    instead, once, and the writes go on."""

    def __init__(self, monkeypatch, errno_code: int, *, after: int = 0, before_failing=None):
        self.real = Path.open
        self.errno_code, self.after, self.before_failing = errno_code, after, before_failing
        outer = self

        def open_path(path, mode="r", *args, **kwargs):
            return outer.open(path, mode, *args, **kwargs)

        monkeypatch.setattr(Path, "open", open_path)

    def open(self, path, mode, *args, **kwargs):
        handle = self.real(path, mode, *args, **kwargs)
        if "w" not in mode or not path.name.endswith(".part"):
            return handle
        outer = self

        class Handle:
            written = 0

            def write(self, data):
                if self.written + len(data) > outer.after:
                    if outer.before_failing is None:
                        raise OSError(outer.errno_code, os.strerror(outer.errno_code))
                    outer.before_failing()  # and the write goes on
                    outer.after = float("inf")
                self.written += len(data)
                return handle.write(data)

            def __enter__(self):
                return self

            def __exit__(self, *exc):
                handle.close()

            def __getattr__(self, name):
                return getattr(handle, name)

        return Handle()


@pytest.mark.parametrize("fmt", ["bvh", "glb"])
def test_no_space_left_mid_write_is_exit_4_and_the_old_output_stays(fmt, tmp_path, monkeypatch):
    FailingWrites(monkeypatch, errno.ENOSPC, after=2000)
    out = tmp_path / f"out.{fmt}"
    out.write_bytes(b"old")
    result = run_cli("convert", KEYS, "-c", HUMANOID, "-o", out)
    assert_refused(result, 4, f"{out}: cannot write output: No space left on device")
    assert listing(tmp_path) == [out.name] and out.read_bytes() == b"old"


# a read-only target -------------------------------------------------------------------------


@pytest.mark.skipif(
    not hasattr(os, "geteuid") or os.geteuid() == 0,
    reason="root writes into a read-only folder (see the EACCES test for root)",
)
@pytest.mark.parametrize("fmt", FORMATS)
def test_a_read_only_folder_is_exit_4(fmt, tmp_path):
    folder = tmp_path / "out"
    folder.mkdir()
    out = folder / f"out.{fmt}"
    out.write_bytes(b"old")
    folder.chmod(0o555)
    try:
        result = run_cli("convert", KEYS, "-c", HUMANOID, "-o", out)
        assert_refused(result, 4, f"{out}: cannot write output: Permission denied")
        assert listing(folder) == [out.name] and out.read_bytes() == b"old"
    finally:
        folder.chmod(0o755)


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize(
    "where, code",
    [("making the temporary file", errno.EACCES), ("renaming it", errno.EROFS)],
)
def test_a_target_that_refuses_the_write_is_exit_4(fmt, where, code, tmp_path, monkeypatch):
    """As a read-only folder (EACCES, as root cannot be refused by permission bits) or a
    read-only file system (EROFS) refuses: when the temporary file is made, or renamed."""

    def refuse(*args, **kwargs):
        raise OSError(code, os.strerror(code))

    real_open = os.open

    def refuse_creating(path, flags, *args, **kwargs):  # the temporary file's O_EXCL open
        if flags & os.O_EXCL:
            refuse()
        return real_open(path, flags, *args, **kwargs)

    if where == "renaming it":
        monkeypatch.setattr(files_module.os, "replace", refuse)
    else:
        monkeypatch.setattr(files_module.os, "open", refuse_creating)
    out = tmp_path / f"out.{fmt}"
    out.write_bytes(b"old")
    result = run_cli("convert", KEYS, "-c", HUMANOID, "-o", out)
    assert_refused(result, 4, f"{out}: cannot write output: {os.strerror(code)}")
    assert listing(tmp_path) == [out.name] and out.read_bytes() == b"old"


def test_an_interruption_right_after_the_temporary_file_is_made_removes_it(tmp_path, monkeypatch):
    """A signal another thread takes runs its Python handler in the main thread between
    any two bytecodes, past pthread_sigmask: here the KeyboardInterrupt comes the moment
    the temporary file exists (before its writer has even been told its name). The file
    is removed and the old output is left as it was."""
    real_close = os.close

    def close_then_interrupt(fd):
        real_close(fd)
        if any(p.name.endswith(".part") for p in tmp_path.iterdir()):
            raise KeyboardInterrupt

    monkeypatch.setattr(files_module.os, "close", close_then_interrupt)
    out = tmp_path / "out.bvh"
    out.write_bytes(b"old")
    with pytest.raises(KeyboardInterrupt):
        files_module.write_atomically(out, b"new")
    assert listing(tmp_path) == [out.name] and out.read_bytes() == b"old"


# an output folder that vanishes ---------------------------------------------------------------


@pytest.mark.parametrize("fmt", FORMATS)
def test_an_output_folder_that_vanishes_during_the_write_is_exit_4(fmt, tmp_path, monkeypatch):
    folder = tmp_path / "out"
    folder.mkdir()
    out = folder / f"out.{fmt}"

    def vanish() -> None:
        shutil.rmtree(folder)

    if fmt in ("bvh", "glb"):
        FailingWrites(monkeypatch, errno.ENOSPC, after=1000, before_failing=vanish)
    elif fmt == "usdz":  # the package is made after its layer is staged elsewhere
        from pxr import UsdUtils

        real_package = UsdUtils.CreateNewUsdzPackage

        def package_after_the_folder_went(*args):
            vanish()
            return real_package(*args)

        monkeypatch.setattr(UsdUtils, "CreateNewUsdzPackage", package_after_the_folder_went)
    else:
        real = usd_module.save_layer

        def save_after_the_folder_went(layer, path, *, where):
            if Path(where) == out:
                vanish()
            return real(layer, path, where=where)

        monkeypatch.setattr(usd_module, "save_layer", save_after_the_folder_went)
    result = run_cli("convert", KEYS, "-c", HUMANOID, "-o", out)
    assert_refused(
        result, 4, f"{out}: cannot write output: folder '{folder}' vanished during the write"
    )
    assert listing(tmp_path) == []


# interrupted mid-write ------------------------------------------------------------------------


def converted_under_a_signal(out: Path, signum: int, delay: float) -> tuple[int, str]:
    """Run a conversion writing a 5,000-frame clip to ``out``; ``delay`` seconds after its
    temporary file appears, send ``signum``. Returns the exit status and stderr."""
    proc = subprocess.Popen(
        [*SKETCHANIM, "convert", str(LONG), "-c", str(HUMANOID), "-o", str(out), "--fps", "1000"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        preexec_fn=default_sigint,
    )
    started = time.monotonic()
    try:
        while not list(out.parent.glob(f".{out.name}.*")) and proc.poll() is None:
            assert time.monotonic() - started < 120
            time.sleep(0.001)
        time.sleep(delay)
        if proc.poll() is None:
            proc.send_signal(signum)
        _, stderr = proc.communicate(timeout=120)
    finally:
        proc.kill()
    return proc.returncode, stderr


def written_whole(out: Path) -> bool:
    """The whole 5,000-frame output (a USD one valid by usd-core's validators)."""
    if out.suffix == ".bvh":
        return read_character_bvh(out).source.n_frames == 5001
    return Usd.Stage.Open(str(out)).GetEndTimeCode() == 5000 and validation_errors(out) == set()


def test_a_signal_during_a_large_write_leaves_no_temporary_file(tmp_path):
    """SIGTERM and SIGINT at several moments of large BVH and USD writes (as the temporary
    file appears, during the write): the process exits 143 or 130 saying so, or finishes
    first; the folder holds the old output or the whole new one, and nothing else (no
    hidden .part, no usd-core temporary). Two conversions at a time, one per core."""
    runs = []
    for k, (fmt, delay) in enumerate([(f, d) for f in ("bvh", "usdc", "usdz") for d in (0, 0.05)]):
        folder = tmp_path / f"run{k}"
        folder.mkdir()
        out = folder / f"out.{fmt}"
        out.write_bytes(b"old")
        runs.append((out, (signal.SIGTERM, signal.SIGINT)[k % 2], delay))
    results: dict[Path, tuple[int, str]] = {}
    cores = threading.Semaphore(2)

    def run(out: Path, signum: int, delay: float) -> None:
        with cores:
            results[out] = converted_under_a_signal(out, signum, delay)

    threads = [threading.Thread(target=run, args=r) for r in runs]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=300)
    said = {signal.SIGTERM: (143, "terminated"), signal.SIGINT: (130, "interrupted")}
    for out, signum, delay in runs:
        status, stderr = results[out]
        assert listing(out.parent) == [out.name], (out, delay, status)
        if status == said[signum][0]:
            assert stderr == f"sketchanim: {said[signum][1]}\n", (out, delay)
            assert out.read_bytes() == b"old" or written_whole(out), (out, delay)
        else:
            # It finished first (the signal came as the interpreter exited, when Python has
            # given the signal back to the system: status -signum after its summary).
            assert status in (0, -signum), (out, delay, status, stderr)
            assert stderr.startswith(f"wrote {out}:") and written_whole(out), (out, delay)
    assert sum(results[out][0] == said[signum][0] for out, signum, _ in runs) >= len(runs) // 2
