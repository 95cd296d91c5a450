"""The results store of a sweep: one folder that a crash never leaves inconsistent.

Layout (see docs/CONTRACTS.md, "Sweep results store")::

    DIR/config.json          sweep configuration, recordings (sha256), software versions, device
    DIR/runs.jsonl           one JSON record per finished run, appended as one write + fsync
    DIR/curves/<id>.npz      post-hijack error curve of a run (written before its record line)
    DIR/figdata/*.npz        particle snapshots, final maps, magnetic profiles (+ index.json)

``<id>`` is the run id with every character outside ``[A-Za-z0-9._+-]`` replaced by ``_``
(:func:`safe_name`); the record's ``curve`` field holds the relative path.

A record line is written only after its curve file exists, so every record's curve is there.
A crash can leave at most a torn last line in ``runs.jsonl``: loading ignores it and
:meth:`ResultsStore.open` with ``resume=True`` truncates it away before appending.
"""

from __future__ import annotations

import io
import json
import os
import re
from pathlib import Path

import numpy as np

from magslam_warp.atomic import atomic_write, atomic_write_text
from magslam_warp.errors import MagslamError, input_error
from magslam_warp.runs_file import read_runs_file

STORE_FORMAT = "magslam-warp-sweep/1"
# config.json sections that must match on --resume; the rest (software, device name, executor,
# out_dir, recording paths) is informational. device_class ("cpu" / "cuda"): records agree on
# every device of a class but not across classes (float rounding of the two kernel builds).
COMPARED_SECTIONS = ("format", "sweep", "recordings", "device_class")
# execution settings: they change where runs go and how they are packed into engine batches,
# never a record (the device string: any GPU, a GPU list, auto with GPUs are all class "cuda")
NOT_COMPARED_SWEEP_KEYS = ("out_dir", "batch_runs", "max_bytes", "device")
# sweep keys computed from other options (reloc_budget = filter.reloc_iterations + grace; the grace
# defaults to hold_steps): a difference there is reported only when no option differs.
DERIVED_KEYS = ("sweep.reloc_grace_steps", "sweep.reloc_budget")   # most direct first


def safe_name(run_id: str) -> str:
    """A file name for a run id."""
    return re.sub(r"[^A-Za-z0-9._+-]", "_", run_id)


def read_runs(path: str | os.PathLike) -> tuple[list[dict], int]:
    """Records of a ``runs.jsonl`` and the byte length of its complete lines (a torn last line
    is ignored; see :mod:`magslam_warp.runs_file`).

    Raises:
        MagslamError: a complete line before the last one is not a JSON object.
    """
    runs = read_runs_file(path)
    return runs.records, runs.good_bytes


def _diffs(a, b, where: str = ""):
    """Dotted path and values of every difference between two JSON values, in key order."""
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            sub = f"{where}.{key}" if where else key
            if key not in a or key not in b:
                yield f"{sub}: {'missing' if key not in a else json.dumps(a[key])} vs " \
                      f"{'missing' if key not in b else json.dumps(b[key])}"
            else:
                yield from _diffs(a[key], b[key], sub)
    elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b)):
            yield from _diffs(x, y, f"{where}[{i}]")
    elif a != b:
        yield f"{where}: {json.dumps(a)} vs {json.dumps(b)}"


def _diff(a, b) -> str | None:
    """The difference to report first: one in an option the user sets, before one in a value
    derived from options (:data:`DERIVED_KEYS`), so that changing ``--hold-steps`` names
    ``hold_steps`` and not the ``reloc_budget`` that follows from it. None when equal."""
    found = list(_diffs(a, b))
    own = [d for d in found if not d.split(":", 1)[0].startswith(DERIVED_KEYS)]
    rank = {k: i for i, k in enumerate(DERIVED_KEYS)}
    derived = sorted(found, key=lambda d: rank.get(d.split(":", 1)[0], len(rank)))
    return (own or derived or [None])[0]


def _compared(config: dict) -> dict:
    out = {k: config.get(k) for k in COMPARED_SECTIONS}
    if isinstance(out.get("sweep"), dict):
        out["sweep"] = {k: v for k, v in out["sweep"].items() if k not in NOT_COMPARED_SWEEP_KEYS}
    if isinstance(out.get("recordings"), list):      # a file may be reached by another path
        out["recordings"] = [{k: v for k, v in r.items() if k != "path"} if isinstance(r, dict) else r
                             for r in out["recordings"]]
    return out


class ResultsStore:
    """Append-only access to one results folder (use :meth:`open`)."""

    def __init__(self, root: Path, config: dict, records: list[dict]):
        self.root = root
        self.config = config
        self._records = records
        self._done = {r.get("run_id") for r in records}

    @classmethod
    def open(cls, root: str | os.PathLike, config: dict, *, resume: bool) -> "ResultsStore":
        """Create or reopen a store for ``config`` (the full config.json object).

        Args:
            root: The folder (created when missing).
            config: The configuration to store; sections :data:`COMPARED_SECTIONS` must equal the
                stored ones on resume.
            resume: Continue a store that has runs; without it such a store is refused.

        Raises:
            MagslamError: the folder has runs and ``resume`` is false; or ``resume`` is true and
                the stored configuration differs (the message names the first differing field).
        """
        root = Path(root)
        if root.exists() and not root.is_dir():
            raise MagslamError(f"{root}: exists and is not a folder")
        runs_path = root / "runs.jsonl"
        records, good = read_runs(runs_path)
        config_path = root / "config.json"
        if not resume:
            if records or (runs_path.exists() and runs_path.stat().st_size > 0):
                raise MagslamError(f"{root}: already holds {len(records)} finished runs; pass --resume to "
                                   "continue that sweep or choose a new --out folder")
        elif config_path.exists():
            try:
                stored = json.loads(config_path.read_text(encoding="utf-8"))
            except (json.JSONDecodeError, UnicodeDecodeError) as exc:
                raise input_error(config_path, f"not valid JSON ({exc.msg})", line=getattr(exc, "lineno", None)) from None
            diff = _diff(_compared(stored), _compared(json.loads(json.dumps(config))))
            if diff:
                raise MagslamError(f"{config_path}: cannot resume, the configuration differs at {diff} "
                                   "(stored vs requested); use the same options or a new --out folder")
        elif records:
            raise MagslamError(f"{config_path}: missing, cannot check that the runs in {runs_path} "
                               "belong to this sweep; use a new --out folder")
        root.mkdir(parents=True, exist_ok=True)
        (root / "curves").mkdir(exist_ok=True)
        (root / "figdata").mkdir(exist_ok=True)
        if runs_path.exists() and runs_path.stat().st_size != good:
            os.truncate(runs_path, good)              # drop a torn last line before appending
        atomic_write_text(config_path, json.dumps(config, indent=2, sort_keys=True) + "\n")
        return cls(root, config, records)

    # --- reading ---
    @property
    def records(self) -> list[dict]:
        """Records in the order they were written (resumed ones first)."""
        return list(self._records)

    @property
    def done(self) -> set[str]:
        """Run ids that have a record."""
        return set(self._done)

    # --- writing ---
    def write_curve(self, run_id: str, arrays: dict[str, np.ndarray]) -> str:
        """Write a run's curve atomically; returns its path relative to the store."""
        rel = f"curves/{safe_name(run_id)}.npz"
        _write_npz(self.root / rel, arrays)
        return rel

    def write_figdata(self, name: str, arrays: dict[str, np.ndarray], meta: dict) -> str:
        """Write ``figdata/<name>.npz`` atomically and list it in ``figdata/index.json``.

        ``name`` may hold one ``/`` for a subfolder (each part is made safe with :func:`safe_name`).
        """
        inner = "/".join(safe_name(part) for part in name.split("/")) + ".npz"
        rel = f"figdata/{inner}"
        _write_npz(self.root / rel, arrays)
        index_path = self.root / "figdata" / "index.json"
        index = json.loads(index_path.read_text(encoding="utf-8")) if index_path.exists() else {}
        index[inner] = meta
        atomic_write_text(index_path, json.dumps(index, indent=2, sort_keys=True) + "\n")
        return rel

    def append(self, record: dict) -> None:
        """Append one record as a single write of a full line, then fsync.

        Raises:
            MagslamError: the run id already has a record.
        """
        rid = record.get("run_id")
        if rid in self._done:
            raise MagslamError(f"{self.root / 'runs.jsonl'}: run {rid} already recorded")
        line = (json.dumps(record, sort_keys=False, allow_nan=False) + "\n").encode("utf-8")
        fd = os.open(self.root / "runs.jsonl", os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            written = os.write(fd, line)
            if written != len(line):                  # practically never for regular files
                os.write(fd, line[written:])
            os.fsync(fd)
        finally:
            os.close(fd)
        self._records.append(record)
        self._done.add(rid)


def _write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    with atomic_write(path, "wb") as fh:
        fh.write(buf.getvalue())


def load_store(root: str | os.PathLike) -> tuple[dict, list[dict]]:
    """(config, records) of a store, read-only (a torn last line is ignored).

    Raises:
        MagslamError: the folder has no config.json.
    """
    root = Path(root)
    config_path = root / "config.json"
    if not config_path.exists():
        raise MagslamError(f"{root}: not a sweep results folder (no config.json)")
    config = json.loads(config_path.read_text(encoding="utf-8"))
    records, _ = read_runs(root / "runs.jsonl")
    return config, records
