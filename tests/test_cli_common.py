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
