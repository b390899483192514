"""formats/files.py, the one place outputs are written: regular files and new paths are
replaced atomically with their permissions kept, symlinks are followed, character devices
and FIFOs are written directly, and nothing temporary survives a failure, Ctrl-C or
SIGTERM. Every file here lives under tmp_path (devices are made there with mknod, as root)."""

from __future__ import annotations

import io
import os
import signal
import stat
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import pytest

from sketchanim.engine.errors import OutputError
from sketchanim.formats.files import atomic_target, same_file, stdout_target, write_atomically

DATA = b"new output \x00\xff" * 1000


def listing(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


@pytest.fixture
def umask_027():
    old = os.umask(0o027)
    yield
    os.umask(old)


def test_a_new_file_gets_0666_less_the_umask_and_no_temporary_file_stays(tmp_path, umask_027):
    out = tmp_path / "out.glb"
    write_atomically(out, DATA)
    assert out.read_bytes() == DATA
    assert stat.S_IMODE(out.stat().st_mode) == 0o640
    assert listing(tmp_path) == ["out.glb"]


def test_a_replaced_file_keeps_its_permission_bits_and_is_replaced_whole(tmp_path):
    out = tmp_path / "out.bvh"
    out.write_bytes(b"old")
    out.chmod(0o604)
    with out.open("rb") as before:  # a reader of the old file keeps reading the old file
        write_atomically(out, DATA)
        assert before.read() == b"old"
    assert out.read_bytes() == DATA
    assert stat.S_IMODE(out.stat().st_mode) == 0o604
    assert listing(tmp_path) == ["out.bvh"]


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() != 0, reason="needs root")
def test_root_replacing_another_users_file_keeps_its_owner(tmp_path):
    out = tmp_path / "out.glb"
    out.write_bytes(b"old")
    os.chown(out, 12345, 23456)
    write_atomically(out, DATA)
    assert (out.stat().st_uid, out.stat().st_gid) == (12345, 23456)


def test_a_library_that_replaces_its_file_still_gives_the_output_its_permissions(
    tmp_path, umask_027
):
    out = tmp_path / "out.usda"
    with atomic_target(out) as tmp:
        assert tmp.parent == tmp_path and tmp.suffix == ".usda"
        other = tmp_path / "library-temp"
        other.write_bytes(DATA)
        other.chmod(0o600)
        os.replace(other, tmp)  # what a library's own safe-save does
    assert out.read_bytes() == DATA
    assert stat.S_IMODE(out.stat().st_mode) == 0o640
    assert listing(tmp_path) == ["out.usda"]


def test_a_symlink_stays_and_the_file_it_names_is_replaced(tmp_path):
    real = tmp_path / "real" / "target.glb"
    real.parent.mkdir()
    real.write_bytes(b"old")
    real.chmod(0o600)
    links = tmp_path / "links"
    links.mkdir()
    link = links / "out.glb"
    link.symlink_to(real)
    write_atomically(link, DATA)
    assert link.is_symlink() and os.readlink(link) == str(real)
    assert real.read_bytes() == DATA
    assert stat.S_IMODE(real.stat().st_mode) == 0o600
    assert listing(links) == ["out.glb"] and listing(real.parent) == ["target.glb"]
    with atomic_target(link) as tmp:
        assert tmp.parent == real.parent  # the temporary file sits beside the target
        tmp.write_bytes(b"by name")
    assert link.is_symlink() and real.read_bytes() == b"by name"
    assert listing(links) == ["out.glb"] and listing(real.parent) == ["target.glb"]


def test_a_dangling_symlink_creates_the_file_it_names(tmp_path):
    link = tmp_path / "out.bvh"
    link.symlink_to("made.bvh")
    write_atomically(link, DATA)
    assert link.is_symlink() and (tmp_path / "made.bvh").read_bytes() == DATA
    assert listing(tmp_path) == ["made.bvh", "out.bvh"]


def read_fifo_in_thread(fifo: Path) -> tuple[threading.Thread, list[bytes]]:
    received: list[bytes] = []

    def read() -> None:
        with open(fifo, "rb") as handle:
            received.append(handle.read())

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    return reader, received


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs on this system")
def test_a_fifo_is_written_directly(tmp_path):
    fifo = tmp_path / "out.glb"
    os.mkfifo(fifo)
    reader, received = read_fifo_in_thread(fifo)
    write_atomically(fifo, DATA)
    reader.join(timeout=30)
    assert received == [DATA]
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode) and listing(tmp_path) == ["out.glb"]


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs on this system")
def test_a_library_writing_by_name_to_a_fifo_writes_in_a_private_folder(tmp_path):
    fifo = tmp_path / "out.usda"
    os.mkfifo(fifo)
    reader, received = read_fifo_in_thread(fifo)
    with atomic_target(fifo) as tmp:
        assert tmp.parent != tmp_path and tmp.suffix == ".usda"
        tmp.write_bytes(DATA)
    reader.join(timeout=30)
    assert received == [DATA]
    assert not tmp.parent.exists()
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode) and listing(tmp_path) == ["out.usda"]


def make_device(path: Path, major: int, minor: int) -> Path:
    """A character device node under tmp_path (root only): never the machine's own."""
    if not hasattr(os, "geteuid") or os.geteuid() != 0:
        pytest.skip("making a device node needs root")
    try:
        os.mknod(path, stat.S_IFCHR | 0o666, os.makedev(major, minor))
    except PermissionError:
        pytest.skip("this container may not make device nodes")
    return path


def test_a_character_device_is_written_directly_and_stays_a_device(tmp_path):
    null = make_device(tmp_path / "null", 1, 3)
    before = os.lstat(null)
    write_atomically(null, DATA)
    with atomic_target(null) as tmp:
        tmp.write_bytes(DATA)
    after = os.lstat(null)
    assert stat.S_ISCHR(after.st_mode) and after.st_rdev == os.makedev(1, 3)
    assert (after.st_ino, after.st_mode) == (before.st_ino, before.st_mode)  # not renamed over
    assert listing(tmp_path) == ["null"] and not tmp.parent.exists()


def test_a_device_that_refuses_the_bytes_is_an_output_error(tmp_path):
    full = make_device(tmp_path / "full", 1, 7)
    with pytest.raises(OutputError) as caught:
        write_atomically(full, DATA)
    assert caught.value.exit_status == 4
    assert str(caught.value) == f"{full}: cannot write output: No space left on device"
    assert stat.S_ISCHR(os.lstat(full).st_mode) and listing(tmp_path) == ["full"]


def test_a_missing_folder_or_a_folder_is_an_output_error(tmp_path):
    out = tmp_path / "missing" / "out.glb"
    for write in (lambda: write_atomically(out, DATA), lambda: atomic_target(out).__enter__()):
        with pytest.raises(OutputError) as caught:
            write()
        assert caught.value.exit_status == 4
        assert str(caught.value) == (
            f"{out}: cannot write output: folder '{tmp_path / 'missing'}' does not exist"
        )
    (tmp_path / "file").write_bytes(b"")
    with pytest.raises(OutputError, match="folder '.*file' is not a folder$"):
        write_atomically(tmp_path / "file" / "out.glb", DATA)
    with pytest.raises(OutputError, match=": cannot write output: it is a folder$"):
        write_atomically(tmp_path, DATA)
    assert listing(tmp_path) == ["file"]


def test_a_failed_block_leaves_the_old_output_and_no_temporary_file(tmp_path):
    out = tmp_path / "out.usdc"
    out.write_bytes(b"old")
    with pytest.raises(OutputError, match=r"out.usdc: cannot write output: Permission denied$"):
        with atomic_target(out) as tmp:
            tmp.write_bytes(b"half")
            raise PermissionError(13, "Permission denied")
    with pytest.raises(ValueError, match="a writer's bug"):
        with atomic_target(out) as tmp:
            tmp.write_bytes(b"half")
            raise ValueError("a writer's bug")
    assert out.read_bytes() == b"old" and listing(tmp_path) == ["out.usdc"]


def test_ctrl_c_during_a_write_leaves_the_old_output_and_no_temporary_file(tmp_path, monkeypatch):
    out = tmp_path / "out.glb"
    out.write_bytes(b"old")
    with pytest.raises(KeyboardInterrupt):
        with atomic_target(out) as tmp:
            tmp.write_bytes(b"half")
            raise KeyboardInterrupt
    assert out.read_bytes() == b"old" and listing(tmp_path) == ["out.glb"]

    def interrupted(*args):
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", interrupted)  # Ctrl-C just before the rename
    with pytest.raises(KeyboardInterrupt):
        write_atomically(out, DATA)
    assert out.read_bytes() == b"old" and listing(tmp_path) == ["out.glb"]


def test_same_file_follows_symlinks_and_hard_links(tmp_path):
    a = tmp_path / "a.glb"
    a.write_bytes(b"x")
    twin = tmp_path / "twin.glb"
    twin.write_bytes(b"x")
    (tmp_path / "link.glb").symlink_to(a)
    os.link(a, tmp_path / "hard.glb")
    assert same_file(a, a) and same_file(tmp_path / "link.glb", a)
    assert same_file(tmp_path / "hard.glb", a)
    assert not same_file(twin, a)  # the same bytes are not the same file
    assert not same_file(tmp_path / "new.glb", a) and not same_file(tmp_path / "new.glb", "new")


def test_stdout_target_copies_the_bytes_to_stdout_and_removes_its_folder(monkeypatch):
    captured = io.BytesIO()
    monkeypatch.setattr(sys, "stdout", io.TextIOWrapper(captured, write_through=True))
    with stdout_target(".usda") as tmp:
        assert tmp.name == "output.usda"
        tmp.write_bytes(DATA)
    assert captured.getvalue() == DATA
    assert not tmp.parent.exists()
    with pytest.raises(OutputError):
        with stdout_target(".bvh") as tmp:
            raise OSError(28, "No space left on device")
    assert captured.getvalue() == DATA and not tmp.parent.exists()


# A real process with the real CLI entry point (its SIGTERM handler and exit statuses): a
# command that writes an output by name and, halfway, waits to be signalled.
SLOW_WRITE = textwrap.dedent(
    """
    import time
    import click
    from sketchanim.cli.main import cli, main, reports_errors
    from sketchanim.formats.files import atomic_target

    @cli.command()
    @click.argument("path")
    @reports_errors
    def slow(path):
        with atomic_target(path) as tmp:
            tmp.write_bytes(b"half an output")
            print("writing", flush=True)
            time.sleep(60)

    main()
    """
)


@pytest.mark.parametrize(
    "signum, status, message",
    [
        (signal.SIGTERM, 143, "sketchanim: terminated"),
        (signal.SIGINT, 130, "sketchanim: interrupted"),
    ],
    ids=["SIGTERM", "SIGINT"],
)
def test_a_signal_during_a_write_leaves_no_temporary_file(tmp_path, signum, status, message):
    out = tmp_path / "out.usda"
    out.write_bytes(b"old")
    proc = subprocess.Popen(
        [sys.executable, "-c", SLOW_WRITE, "slow", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # SIGINT as a terminal delivers it, even where the suite runs as a background job
        # (started with SIGINT ignored, which the child would inherit).
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        assert proc.stdout.readline() == "writing\n"
        assert len(listing(tmp_path)) == 2  # the output and its temporary sibling
        proc.send_signal(signum)
        _, stderr = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == status
    assert stderr.strip() == message
    assert listing(tmp_path) == ["out.usda"] and out.read_bytes() == b"old"


def test_the_temporaries_a_killed_writer_left_are_removed_and_nothing_else(tmp_path):
    from sketchanim.formats.files import remove_temporaries_in, remove_temporaries_of

    outputs = [tmp_path / "out" / f"{k:03d}.glb" for k in range(300)] + [tmp_path / "b.usda"]
    (tmp_path / "out").mkdir()
    left = [p.parent / f".{p.name}.k1ll3d_{k % 10}{s}" for k, p in enumerate(outputs)
            for s in (".part", p.suffix)]  # fmt: skip
    others = [
        tmp_path / "out" / ".999.glb.k1ll3d_x.part",  # not one of the outputs
        tmp_path / "out" / ".000.glb.k1ll3d_x.usda",  # not the output's suffix
        tmp_path / "out" / ".000.glb.k1ll3d.part",  # not 8 random characters
        tmp_path / "out" / "000.glb",  # the output itself
        tmp_path / ".b.usda.k1ll3d_x.part.bak",
    ]
    for path in left + others:
        path.write_bytes(b"half a file")
    assert sorted(remove_temporaries_of(outputs)) == sorted(left)
    assert sorted(p for p in tmp_path.rglob("*") if p.is_file()) == sorted(others)
    textures = tmp_path / "out" / "b_textures"
    textures.mkdir()
    (textures / ".skin.png.abcd_123.png").write_bytes(b"")
    (textures / "skin.png").write_bytes(b"")
    assert remove_temporaries_in(textures) == [textures / ".skin.png.abcd_123.png"]
    assert remove_temporaries_in(tmp_path / "none") == []
