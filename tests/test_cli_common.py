"""The CLI's error boundary: input and file errors are one line on stderr with exit code 2."""

from __future__ import annotations

import typer
from typer.testing import CliRunner

from magslam_warp.cli.common import error_boundary
from magslam_warp.errors import MagslamError

runner = CliRunner()


def _app(exc: BaseException) -> typer.Typer:
    app = typer.Typer()

    @app.command()
    @error_boundary
    def boom() -> None:
        raise exc

    return app


def test_magslam_error_is_one_line_exit_2():
    result = runner.invoke(_app(MagslamError("log.txt:12: expected 181 readings, got 180")), [])
    assert result.exit_code == 2
    assert result.stderr == "magslam-warp: error: log.txt:12: expected 181 readings, got 180\n"
    assert "Traceback" not in result.output


def test_os_error_names_the_file():
    result = runner.invoke(_app(PermissionError(13, "Permission denied", "/out/report.md")), [])
    assert result.exit_code == 2
    assert result.stderr == "magslam-warp: error: /out/report.md: Permission denied\n"


def test_other_exceptions_are_not_hidden():
    result = runner.invoke(_app(ZeroDivisionError("bug")), [])
    assert result.exit_code == 1 and isinstance(result.exception, ZeroDivisionError)


def test_warnings_are_one_line():
    import warnings

    app = typer.Typer()

    @app.command()
    @error_boundary
    def warn() -> None:
        warnings.warn("tail.mcap: truncated after byte 681033; read up to the last whole message")

    result = runner.invoke(app, [])
    assert result.exit_code == 0
    assert result.stderr == ("magslam-warp: warning: tail.mcap: truncated after byte 681033; "
                             "read up to the last whole message\n")


def test_runtime_failures_exit_1_and_bad_input_exits_2():
    """click's and evo's convention: 2 for bad input or usage, 1 for a command that failed while running."""
    import errno

    from magslam_warp.errors import MagslamRuntimeError

    cases = [
        (MagslamRuntimeError("sweep: task a:s0:h0:laser failed 3 times (worker died)"), 1,
         "magslam-warp: error: sweep: task a:s0:h0:laser failed 3 times (worker died)\n"),
        (OSError(errno.ENOSPC, "No space left on device", "/out/v.mcap"), 1,
         "magslam-warp: error: /out/v.mcap: No space left on device\n"),
        (MemoryError(), 1, "magslam-warp: error: out of memory\n"),
        (OSError(errno.EACCES, "Permission denied", "/out/v.mcap"), 2,
         "magslam-warp: error: /out/v.mcap: Permission denied\n"),
        (MagslamError("log.txt:3: expected a number"), 2, "magslam-warp: error: log.txt:3: expected a number\n"),
    ]
    for exc, code, stderr in cases:
        result = runner.invoke(_app(exc), [])
        assert (result.exit_code, result.stderr) == (code, stderr), exc


def test_os_failure_tells_a_full_disk_from_a_bad_path():
    import errno

    from magslam_warp.errors import MagslamRuntimeError, os_failure

    full = os_failure("/out/v.mcap", OSError(errno.ENOSPC, "No space left on device"))
    assert isinstance(full, MagslamRuntimeError) and full.exit_code == 1
    assert str(full) == "/out/v.mcap: cannot write (No space left on device)"
    missing = os_failure("/nope/v.mcap", FileNotFoundError(errno.ENOENT, "No such file or directory"))
    assert type(missing) is MagslamError and missing.exit_code == 2


def test_version_and_usage_errors():
    from magslam_warp import __version__
    from magslam_warp.cli.main import app

    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0 and result.stdout == f"magslam-warp {__version__}\n"
    assert runner.invoke(app, ["info", "--no-such-option"]).exit_code == 2      # click's usage error
    assert "Exit codes" in " ".join(runner.invoke(app, ["--help"]).stdout.split())
