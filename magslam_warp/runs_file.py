"""``runs.jsonl``, the record file of a results store: the one parser (the sweep and the report).

The sweep appends one full line (record + newline) per finished run in one write, so a crash
can leave only a torn last line: a tail without its newline, or a garbled last line with
nothing after it. Such a line is ignored (and its number reported); any other line that is not
a JSON object means the store is damaged.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from magslam_warp.errors import input_error


@dataclass
class RunsFile:
    """What :func:`read_runs_file` found.

    Attributes:
        records: The records, in file order.
        lines: Line number of each record.
        good_bytes: Byte length of the complete lines (where an append continues after a torn one).
        torn_line: Number of the torn last line that was ignored, or None.
    """

    records: list[dict] = field(default_factory=list)
    lines: list[int] = field(default_factory=list)
    good_bytes: int = 0
    torn_line: int | None = None


def read_runs_file(path: str | os.PathLike) -> RunsFile:
    """Read a ``runs.jsonl`` (a missing file has no records).

    Raises:
        MagslamError: a line before the last one is not a JSON object.
    """
    p = Path(path)
    out = RunsFile()
    if not p.exists():
        return out
    data = p.read_bytes()
    pos = 0
    lineno = 0
    while pos < len(data):
        lineno += 1
        nl = data.find(b"\n", pos)
        if nl < 0:
            out.torn_line = lineno                    # torn: no newline
            break
        line = data[pos:nl]
        try:
            rec = json.loads(line.decode("utf-8")) if line.strip() else None
        except (UnicodeDecodeError, json.JSONDecodeError, RecursionError):  # RecursionError: nested too deep
            rec = False
        if rec is False or (rec is not None and not isinstance(rec, dict)):
            if data.find(b"\n", nl + 1) < 0 and not data[nl + 1:].strip():
                out.torn_line = lineno                # a garbled last line: torn as well
                break
            raise input_error(p, "not a JSON object (the store is damaged)", line=lineno)
        if rec is not None:
            out.records.append(rec)
            out.lines.append(lineno)
        pos = out.good_bytes = nl + 1
    return out
