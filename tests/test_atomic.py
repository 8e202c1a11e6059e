from __future__ import annotations

import os

import pytest

from gridmap_cli.atomic import OutputSet, write_file_atomic
from gridmap_cli.errors import OutputError


def test_stage_and_write_bytes_commit_together(tmp_path):
    with OutputSet(tmp_path) as out:
        tmp = out.stage("a.txt")
        tmp.write_text("A")
        target = out.write_bytes("b.bin", b"B")
        assert tmp.parent == tmp_path and tmp.name.startswith(".a.txt.")
        assert not (tmp_path / "a.txt").exists()  # nothing visible before the end
    assert target == tmp_path / "b.bin"
    assert (tmp_path / "a.txt").read_text() == "A"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.bin"]


def test_exception_discards_everything(tmp_path):
    (tmp_path / "a.txt").write_text("old")
    with pytest.raises(ValueError, match="boom"), OutputSet(tmp_path) as out:
        out.write_bytes("a.txt", b"new")
        out.write_bytes("c.txt", b"new")
        raise ValueError("boom")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]
    assert (tmp_path / "a.txt").read_text() == "old"


def test_permissions_follow_umask_or_existing_file(tmp_path):
    (tmp_path / "keep.txt").write_text("x")
    os.chmod(tmp_path / "keep.txt", 0o640)
    with OutputSet(tmp_path) as out:
        out.write_bytes("keep.txt", b"y")
        out.write_bytes("new.txt", b"y")
    assert (tmp_path / "keep.txt").stat().st_mode & 0o777 == 0o640
    mask = os.umask(0)
    os.umask(mask)
    assert (tmp_path / "new.txt").stat().st_mode & 0o777 == 0o666 & ~mask


def test_target_is_a_folder(tmp_path):
    (tmp_path / "d").mkdir()
    with pytest.raises(OutputError, match="is a folder"), OutputSet(tmp_path) as out:
        out.write_bytes("d", b"x")
    assert [p.name for p in tmp_path.iterdir()] == ["d"]


def test_double_stage_is_a_bug(tmp_path):
    with pytest.raises(ValueError, match="twice"), OutputSet(tmp_path) as out:
        out.stage("a")
        out.stage("a")
    assert list(tmp_path.iterdir()) == []


def test_write_file_atomic(tmp_path):
    assert write_file_atomic(tmp_path / "x", b"1").read_bytes() == b"1"
    with pytest.raises(OutputError, match="does not exist"):
        write_file_atomic(tmp_path / "no" / "x", b"1")


def test_write_together_stages_files_side_by_side(tmp_path):
    with OutputSet(tmp_path) as out:
        targets = out.write_together(["a", "b"], [(b"1", b""), (b"2", b"x"), (b"", b"y")])
        assert not (tmp_path / "a").exists()  # staged, not yet committed
    assert targets == [tmp_path / "a", tmp_path / "b"]
    assert (tmp_path / "a").read_bytes() == b"12" and (tmp_path / "b").read_bytes() == b"xy"


def test_write_together_failing_leaves_the_old_files(tmp_path):
    (tmp_path / "a").write_bytes(b"old")

    def chunks():
        yield b"new", b"new"
        raise OSError(28, "No space left on device")

    with pytest.raises(OutputError, match="No space left"), OutputSet(tmp_path) as out:
        out.write_together(["a", "b"], chunks())
    assert (tmp_path / "a").read_bytes() == b"old" and not (tmp_path / "b").exists()
    assert os.listdir(tmp_path) == ["a"]


def test_every_file_is_synced_on_threads_of_its_own_before_any_rename(tmp_path, monkeypatch):
    """The fsyncs of a set run together (the file system writes them out at once), and
    only once all have succeeded is any target replaced."""
    import threading
    import time

    synced: list[tuple[int, int]] = []  # (thread, inode) of each fsync'ed file
    real = os.fsync

    def noted(fd):
        time.sleep(0.05)  # long enough for the others to start meanwhile
        synced.append((threading.get_ident(), os.fstat(fd).st_ino))
        return real(fd)

    monkeypatch.setattr(os, "fsync", noted)
    with OutputSet(tmp_path) as out:
        for name in ("a", "b", "c"):
            out.write_bytes(name, name.encode())
        staged = {os.stat(tmp).st_ino for tmp, _target in out._staged}
        assert not any((tmp_path / name).exists() for name in "abc")
    files = {inode for _thread, inode in synced}
    assert files >= staged  # every temporary (and then the folder)
    assert len({thread for thread, inode in synced if inode in staged}) == 3
    assert [(tmp_path / name).read_bytes() for name in "abc"] == [b"a", b"b", b"c"]


def test_a_failed_sync_of_any_file_replaces_none_and_names_it(tmp_path, monkeypatch):
    for name in ("a", "b", "c"):
        (tmp_path / name).write_bytes(b"old")
    real = os.fsync

    def failing_for_c(fd):
        if os.path.basename(os.readlink(f"/proc/self/fd/{fd}")).startswith(".c."):
            raise OSError(5, "I/O error")
        return real(fd)

    monkeypatch.setattr(os, "fsync", failing_for_c)
    with (pytest.raises(OutputError, match=r"/c: cannot write: \[Errno 5\] I/O error"),
          OutputSet(tmp_path) as out):
        for name in ("a", "b", "c"):
            out.write_bytes(name, b"new")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "b", "c"]  # no temporary
    assert {(tmp_path / name).read_bytes() for name in "abc"} == {b"old"}
