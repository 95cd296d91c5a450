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
    assert list(tmp_path.iterdir()) == []  # the folder made for it is removed too


def test_folders_made_for_a_failed_output_are_removed_but_not_older_ones(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "keep.txt").write_text("x")
    with pytest.raises(RuntimeError):
        with atomic_write(tmp_path / "a" / "b" / "c" / "new.bin") as fh:
            fh.write(b"x")
            raise RuntimeError("bad input")
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == ["keep.txt"]


def test_a_temporary_left_by_a_killed_writer_is_removed_by_the_next_write(tmp_path):
    import signal
    import subprocess
    import sys
    import textwrap

    target = tmp_path / "out.mcap"
    code = textwrap.dedent(f"""
        import sys, time
        from magslam_warp.atomic import atomic_write
        with atomic_write({str(target)!r}) as fh:
            fh.write(b"half")
            fh.flush()
            print("writing", flush=True)
            time.sleep(60)
        """)
    writer = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert writer.stdout.readline().strip() == "writing"
    os.kill(writer.pid, signal.SIGKILL)
    writer.wait()
    leftovers = [p.name for p in tmp_path.iterdir()]
    assert len(leftovers) == 1 and leftovers[0].startswith(".out.mcap.") and leftovers[0].endswith(".tmp")
    other = tmp_path / ".other.mcap.x.1.y.tmp"          # another target's: not touched
    other.write_text("x")
    atomic_write_text(target, "done")
    assert sorted(p.name for p in tmp_path.iterdir()) == [".other.mcap.x.1.y.tmp", "out.mcap"]


def test_a_full_disk_names_the_output(tmp_path):
    import errno

    with pytest.raises(OSError) as err:
        with atomic_write(tmp_path / "out.mcap") as fh:
            fh.write(b"x")
            raise OSError(errno.ENOSPC, "No space left on device")
    assert err.value.filename == str(tmp_path / "out.mcap") and err.value.errno == errno.ENOSPC
    assert list(tmp_path.iterdir()) == []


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


@pytest.mark.parametrize("kind", ["fifo", "folder", "link to a fifo"])
def test_a_target_that_is_not_a_regular_file_is_refused_and_left_as_it_is(tmp_path, kind):
    # os.replace would put a regular file where a FIFO or a device node stood (as root, over
    # /dev/null or /dev/full), or fail naming the temporary file where a folder stands.
    target = tmp_path / "out"
    if kind == "folder":
        target.mkdir()
    else:
        os.mkfifo(tmp_path / "fifo" if kind == "link to a fifo" else target)
        if kind == "link to a fifo":
            target.symlink_to(tmp_path / "fifo")
    before = sorted(p.name for p in tmp_path.iterdir())
    with pytest.raises(OSError) as caught:
        with atomic_write(target, "w") as fh:
            fh.write("data")
    assert caught.value.filename == str(target)
    assert "not a regular file" in caught.value.strerror
    assert sorted(p.name for p in tmp_path.iterdir()) == before          # no temporary left
    assert target.is_dir() if kind == "folder" else target.is_fifo()
