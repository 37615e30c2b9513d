"""mrta.files: atomic writes onto regular files only, bounded reads of regular files only, JSON
with unique keys, output paths checked before a long run.

Special files are made in tmp_path (a FIFO, a device node where allowed); nothing here touches
the real /dev.
"""

from __future__ import annotations

import json
import os
import stat
import threading
from pathlib import Path

import pytest

from mrta import files
from mrta.files import (
    atomic_write,
    check_writable,
    check_writable_dir,
    read_bytes,
    read_json,
    write_json,
)

needs_fifo = pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs on this system")


def _fifo(path: Path) -> Path:
    os.mkfifo(path)
    return path


def _null_device(path: Path) -> Path:
    """A character device node like /dev/null (1, 3), made in tmp_path; skip where not allowed."""
    try:
        os.mknod(path, stat.S_IFCHR | 0o666, os.makedev(1, 3))
    except (AttributeError, PermissionError, OSError) as exc:
        pytest.skip(f"cannot make a device node here ({exc})")
    return path


# ---- writing ---------------------------------------------------------------------------------
def test_write_through_a_symlink_keeps_the_link_and_updates_its_target(tmp_path):
    target = tmp_path / "real" / "data.json"
    target.parent.mkdir()
    target.write_text('{"old": true}\n')
    link = tmp_path / "link.json"
    link.symlink_to(target)
    assert write_json(link, {"new": 1}) == link
    assert link.is_symlink() and os.readlink(link) == str(target)
    assert json.loads(target.read_text()) == {"new": 1}
    assert sorted(p.name for p in target.parent.iterdir()) == ["data.json"]  # no temp left
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.json", "real"]


def test_write_through_a_dangling_symlink_creates_its_target(tmp_path):
    target = tmp_path / "made.json"
    link = tmp_path / "link.json"
    link.symlink_to(target)
    write_json(link, [1, 2])
    assert link.is_symlink() and json.loads(target.read_text()) == [1, 2]


@needs_fifo
def test_write_onto_a_fifo_is_refused_and_the_fifo_stays(tmp_path):
    fifo = _fifo(tmp_path / "pipe.json")
    with pytest.raises(ValueError, match=r"pipe\.json: is a FIFO \(named pipe\), not a regular"):
        write_json(fifo, {"a": 1})
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pipe.json"]


@needs_fifo
def test_write_through_a_symlink_to_a_fifo_names_both(tmp_path):
    fifo = _fifo(tmp_path / "pipe")
    link = tmp_path / "out.png"
    link.symlink_to(fifo)
    with pytest.raises(ValueError, match=r"out\.png \(-> .*pipe\): is a FIFO"):
        atomic_write(link, lambda f: f.write(b"png"), binary=True)
    assert link.is_symlink() and stat.S_ISFIFO(os.stat(link).st_mode)


def test_write_onto_a_device_node_is_refused(tmp_path):
    device = _null_device(tmp_path / "null")
    with pytest.raises(ValueError, match="is a character device"):
        write_json(device, {})
    assert stat.S_ISCHR(os.lstat(device).st_mode)


def test_write_onto_a_directory_is_refused(tmp_path):
    folder = tmp_path / "out.json"
    folder.mkdir()
    with pytest.raises(ValueError, match=r"out\.json: is a directory, not a regular file"):
        write_json(folder, {})
    assert folder.is_dir() and not any(folder.iterdir())


def test_write_below_a_file_names_the_file(tmp_path):
    blocker = tmp_path / "results"
    blocker.write_text("not a folder")
    with pytest.raises(ValueError, match=r"results is a file, not a folder"):
        write_json(blocker / "sub" / "x.json", {})
    assert blocker.read_text() == "not a folder"


def test_write_keeps_the_old_file_when_the_writer_fails(tmp_path):
    path = tmp_path / "x.txt"
    path.write_text("old")

    def broken(handle):
        handle.write("half")
        raise RuntimeError("boom")

    with pytest.raises(RuntimeError):
        atomic_write(path, broken)
    assert path.read_text() == "old" and sorted(tmp_path.iterdir()) == [path]


# ---- checking an output before the work --------------------------------------------------------
def test_check_writable_accepts_new_and_existing_files_and_creates_nothing(tmp_path):
    assert check_writable(tmp_path / "new" / "deeper" / "t.json") == tmp_path / "new/deeper/t.json"
    existing = tmp_path / "t.json"
    existing.write_text("{}")
    assert check_writable(existing) == existing
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.json"]  # no folder, no probe left


@needs_fifo
def test_check_writable_refuses_what_a_write_would_refuse(tmp_path):
    with pytest.raises(ValueError, match="is a FIFO"):
        check_writable(_fifo(tmp_path / "f"))
    (tmp_path / "d").mkdir()
    with pytest.raises(ValueError, match="is a directory"):
        check_writable(tmp_path / "d")
    (tmp_path / "file").write_text("")
    with pytest.raises(ValueError, match=r"file is a file, not a folder"):
        check_writable(tmp_path / "file" / "t.json")


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="no /proc")
def test_check_writable_refuses_proc():
    with pytest.raises(ValueError, match=r"/proc/mrta-test\.json: cannot write in /proc"):
        check_writable("/proc/mrta-test.json")


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root writes anywhere")
def test_check_writable_refuses_a_read_only_folder(tmp_path):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        with pytest.raises(ValueError, match=r"cannot write in .*ro"):
            check_writable(folder / "t.json")
        with pytest.raises(ValueError, match=r"cannot write in .*ro"):
            check_writable_dir(folder / "results")
    finally:
        folder.chmod(0o755)


def test_check_writable_dir(tmp_path):
    assert check_writable_dir(tmp_path / "a" / "b") == tmp_path / "a" / "b"
    assert not (tmp_path / "a").exists()  # nothing created
    assert check_writable_dir(tmp_path) == tmp_path
    (tmp_path / "plain").write_text("x")
    with pytest.raises(ValueError, match=r"plain: is a file, not a folder"):
        check_writable_dir(tmp_path / "plain")
    with pytest.raises(ValueError, match=r"plain is a file, not a folder"):
        check_writable_dir(tmp_path / "plain" / "sub")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plain"]


# ---- reading -----------------------------------------------------------------------------------
@needs_fifo
def test_reading_a_fifo_is_refused_without_blocking(tmp_path):
    fifo = _fifo(tmp_path / "scenario.json")
    outcome: list[BaseException | object] = []

    def read() -> None:
        try:
            outcome.append(read_json(fifo))
        except BaseException as exc:
            outcome.append(exc)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    reader.join(10.0)
    if reader.is_alive():  # blocked in open(): give it a writer and EOF, then fail
        fd = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)
        os.close(fd)
        reader.join(10.0)
        pytest.fail("reading a FIFO blocked")
    assert isinstance(outcome[0], ValueError)
    assert "scenario.json: is a FIFO (named pipe), not a regular file" in str(outcome[0])


def test_reading_a_device_node_is_refused(tmp_path):
    link = tmp_path / "trace.json"
    link.symlink_to(_null_device(tmp_path / "null"))
    with pytest.raises(ValueError, match=r"trace\.json \(-> .*null\): is a character device"):
        read_json(link)


def test_reading_a_directory_is_refused(tmp_path):
    with pytest.raises(ValueError, match="is a directory, not a regular file"):
        read_json(tmp_path)


def test_reading_through_a_symlink_to_a_regular_file_works(tmp_path):
    target = tmp_path / "real.json"
    target.write_text('{"a": [1, 2]}')
    link = tmp_path / "link.json"
    link.symlink_to(target)
    assert read_json(link) == {"a": [1, 2]}


@pytest.mark.skipif(not Path("/proc/self/status").is_file(), reason="no /proc")
def test_reads_stop_at_the_limit_whatever_the_size_claims(monkeypatch):
    # /proc files claim 0 bytes (as devices do) and hold more: the read itself is bounded.
    status = Path("/proc/self/status")
    assert status.stat().st_size == 0
    with pytest.raises(ValueError, match="more than the 16 bytes allowed"):
        read_bytes(status, limit=16)
    monkeypatch.setattr(files, "MAX_JSON_BYTES", 16)
    with pytest.raises(ValueError, match="more than the 16 bytes allowed"):
        read_json(status)


def test_file_larger_than_the_limit_is_refused_before_reading(tmp_path):
    path = tmp_path / "big.json"
    path.write_text("[" + "0," * 20 + "0]")
    with pytest.raises(ValueError, match="43 bytes is larger than the 16 allowed"):
        read_bytes(path, limit=16)


def test_missing_and_non_utf8_files(tmp_path):
    with pytest.raises(ValueError, match="cannot read"):
        read_json(tmp_path / "missing.json")
    (tmp_path / "latin.json").write_bytes(b'{"a": "\xe9"}')
    with pytest.raises(ValueError, match="not UTF-8"):
        read_json(tmp_path / "latin.json")


# ---- JSON --------------------------------------------------------------------------------------
def test_duplicate_keys_are_refused_with_the_key(tmp_path):
    path = tmp_path / "dup.json"
    path.write_text('{"format": "x", "tasks": {"x": [1], "x": [2]}}')
    with pytest.raises(ValueError, match=r"dup\.json: duplicate key 'x'"):
        read_json(path)
    with pytest.raises(ValueError, match="duplicate key 'a'"):
        files.loads('[{"b": 1}, {"a": 1, "a": 1}]')
    assert files.loads('{"a": {"a": 1}, "b": [{"a": 2}]}') == {"a": {"a": 1}, "b": [{"a": 2}]}
