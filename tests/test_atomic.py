"""atomic_write: a failed write leaves the old file (or none), and outputs get ordinary permissions."""

from __future__ import annotations

import os

import pytest

from magslam_warp.atomic import atomic_write, atomic_write_text


def test_failure_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "out.txt"
    atomic_write_text(target, "old\n")
    with pytest.raises(RuntimeError):
        with atomic_write(target, "w") as fh:
            fh.write("half")
            raise RuntimeError("bad input half-way")
    assert target.read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]


def test_failure_on_a_new_file_leaves_nothing(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        with atomic_write(tmp_path / "sub" / "new.bin") as fh:
            fh.write(b"x")
            raise KeyboardInterrupt
    assert list((tmp_path / "sub").iterdir()) == []


def test_permissions_follow_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "a.txt", "a")
    finally:
        os.umask(old)
    assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o644


def test_read_and_append_modes_are_refused(tmp_path):
    for mode in ("r", "ab"):
        with pytest.raises(ValueError):
            with atomic_write(tmp_path / "x", mode):
                pass


def test_unwritable_target_is_named_not_the_temporary(tmp_path):
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    with pytest.raises(OSError) as err:
        atomic_write_text(blocker / "out.mcap", "data")
    assert err.value.filename == str(blocker / "out.mcap")
    assert ".tmp" not in str(err.value)
