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
