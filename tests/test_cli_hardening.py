"""Hostile inputs and options through the CLI: one line, exit 2, nothing blocked, nothing overwritten."""

from __future__ import annotations

import errno
import os
import threading

import pytest
from typer.testing import CliRunner

from io_fixtures import make_recording
from magslam_warp.cli.main import app
from magslam_warp.io import save_recording

runner = CliRunner()


def one_error_line(result, message: str) -> str:
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("magslam-warp: error: "), result.stderr
    assert message in lines[0], lines[0]
    return lines[0]


class _Unblocker:
    """Opens a FIFO's writing end whenever a reader waits on it, so a reader that wrongly opened the
    FIFO gets an empty file instead of blocking the test forever."""

    def __init__(self, path):
        self.path, self.stop = path, threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self.stop.wait(0.05):
            try:
                os.close(os.open(self.path, os.O_WRONLY | os.O_NONBLOCK))
            except OSError as exc:
                if exc.errno != errno.ENXIO:  # ENXIO: no reader yet
                    raise

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join()


@pytest.mark.parametrize("name", ["in.fifo", "in.txt", "in.mcap"])
@pytest.mark.parametrize("command", ["info", "convert"])
def test_a_fifo_as_input_is_refused_without_opening_it(tmp_path, name, command):
    fifo = tmp_path / name
    os.mkfifo(fifo)
    args = [command, str(fifo)] + ([str(tmp_path / "out.txt")] if command == "convert" else [])
    with _Unblocker(fifo):
        result = runner.invoke(app, args)
    one_error_line(result, f"{fifo}: not a regular file (a FIFO)")
    assert not (tmp_path / "out.txt").exists()


def test_a_folder_as_input_is_named_as_one(tmp_path):
    (tmp_path / "d.txt").mkdir()
    one_error_line(runner.invoke(app, ["info", str(tmp_path / "d.txt")]), "d.txt: not a regular file (a folder)")


@pytest.mark.parametrize("link", ["same", "symlink", "hardlink", "dotted"])
@pytest.mark.parametrize("extra", [[], ["--format", "mcap"], ["--foxglove"]])
def test_convert_refuses_to_write_over_its_input(tmp_path, link, extra):
    src = tmp_path / "in.txt"
    save_recording(make_recording(), src)
    before = src.read_bytes()
    dst = {"same": src, "dotted": tmp_path / "." / "in.txt", "symlink": tmp_path / "ln.txt",
           "hardlink": tmp_path / "hl.mcap"}[link]
    if link == "symlink":
        dst.symlink_to(src)
    elif link == "hardlink":
        os.link(src, dst)
    one_error_line(runner.invoke(app, ["convert", str(src), str(dst), *extra]),
                   f"{dst}: is the input {src}; write the output to another file")
    assert src.read_bytes() == before
