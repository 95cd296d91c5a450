"""The results store of a sweep: one folder that a crash never leaves inconsistent.

Layout (see docs/CONTRACTS.md, "Sweep results store")::

    DIR/config.json          sweep configuration, recordings (sha256), software versions, device
    DIR/sweep.lock           held (flock) by the one sweep writing the store: pid, host, start time
    DIR/runs.jsonl           one JSON record per finished run; a batch's lines appended as one write + fsync
    DIR/curves/<id>.npz      post-hijack error curve of a run (written before its record line)
    DIR/figdata/*.npz        particle snapshots, final maps, magnetic profiles (+ index.json)

``<id>`` is the run id with every character outside ``[A-Za-z0-9._+-]`` replaced by ``_``
(:func:`safe_name`); the record's ``curve`` field holds the relative path.

A record line is written only after its curve file exists, so every record's curve is there.
A crash can leave at most a torn last line in ``runs.jsonl``: loading ignores it and
:meth:`ResultsStore.open` with ``resume=True`` truncates it away before appending.

One sweep at a time writes a store: :meth:`ResultsStore.open` takes an exclusive ``flock`` on
``sweep.lock`` (released when the store is closed or its process ends, however it ends), and a
second sweep on the same folder fails at once naming the holder. Everything a resume relies on
(config.json is a sweep configuration, every record carries the fields the sweep reads, no run is
recorded twice) is checked before anything in the folder is rewritten. A store that this call
created and that got no record (the sweep failed or was interrupted before its first batch
finished) is removed again by :meth:`ResultsStore.discard`.
"""

from __future__ import annotations

import datetime as _dt
import errno
import fcntl
import io
import json
import os
import re
import shutil
import socket
from pathlib import Path

import numpy as np

from magslam_warp.atomic import atomic_write, atomic_write_text, remove_stale_temporaries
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
LOCK_NAME = "sweep.lock"
# what every record of a sweep carries and --resume / the summary read (name: JSON type)
RECORD_FIELDS = {"run_id": str, "recording": str, "mode": str, "seed": int, "hijack_index": int}


def safe_name(run_id: str) -> str:
    """A file name for a run id."""
    return re.sub(r"[^A-Za-z0-9._+-]", "_", run_id)


def read_runs(path: str | os.PathLike) -> tuple[list[dict], int]:
    """Records of a ``runs.jsonl`` and the byte length of its complete lines (a torn last line
    is ignored; see :mod:`magslam_warp.runs_file`).

    Raises:
        MagslamError: a complete line before the last one is not a JSON object.
    """
    records, good, _ = _read_runs(Path(path))
    return records, good


def _read_runs(p: Path) -> tuple[list[dict], int, list[int]]:
    """:func:`read_runs` plus the line number of each record."""
    runs = read_runs_file(p)
    return runs.records, runs.good_bytes, runs.lines


def check_records(path: Path, records: list[dict], lines: list[int],
                  fields: dict[str, type] = RECORD_FIELDS) -> None:
    """Every record carries ``fields`` with their JSON types, and no run id comes twice.

    Raises:
        MagslamError: ``<runs.jsonl>:<line>: ...`` for the first record that does not.
    """
    seen: dict[str, int] = {}
    for rec, line in zip(records, lines):
        for name, kind in fields.items():
            value = rec.get(name)
            if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
                got = "missing" if name not in rec else f"{type(value).__name__} {json.dumps(value)[:40]}"
                raise input_error(path, f"record has no {kind.__name__} {name!r} ({got}); the store is damaged "
                                        f"or not written by a sweep", line=line)
        rid = rec["run_id"]
        if rid in seen:
            raise input_error(path, f"run {rid[:80]!r} is recorded twice (first at line {seen[rid]}); the store "
                                    f"is damaged", line=line)
        seen[rid] = line


def _read_config(config_path: Path) -> dict:
    """config.json of a store: a JSON object of this store format.

    Raises:
        MagslamError: not JSON, not an object, or another format (naming the file and line).
    """
    try:
        stored = json.loads(config_path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        line = getattr(exc, "lineno", None)
        raise input_error(config_path, f"not valid JSON ({getattr(exc, 'msg', exc)})", line=line) from None
    except RecursionError:
        raise input_error(config_path, "not valid JSON (nested too deeply)") from None
    if not isinstance(stored, dict) or stored.get("format") != STORE_FORMAT:
        got = (f"format {json.dumps(stored.get('format'))[:40]}" if isinstance(stored, dict)
               else f"a JSON {type(stored).__name__}")
        raise input_error(config_path, f"not a sweep configuration (expected a JSON object with format "
                                       f"{STORE_FORMAT!r}, got {got})")
    return stored


def _read_index(path: Path) -> dict:
    """figdata/index.json as a dict ({} when missing).

    Raises:
        MagslamError: it is not a JSON object (naming the file).
    """
    if not path.exists():
        return {}
    try:
        index = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
        raise input_error(path, f"not valid JSON ({getattr(exc, 'msg', exc)})", line=getattr(exc, "lineno", None)) from None
    if not isinstance(index, dict):
        raise input_error(path, f"not a figure index (expected a JSON object, got a JSON {type(index).__name__})")
    return index


def _lock(root: Path) -> int:
    """Take the store's exclusive lock; returns its file descriptor.

    Raises:
        MagslamError: another process holds it (the message names its pid, host and start).
    """
    path = root / LOCK_NAME
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise MagslamError(f"{path}: cannot create the store lock: {exc.strerror or exc}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        holder = os.pread(fd, 256, 0).decode("utf-8", "replace").strip() if exc.errno in (
            errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES) else ""
        os.close(fd)
        if not holder and exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            raise MagslamError(f"{path}: cannot lock the store: {exc.strerror or exc}") from None
        raise MagslamError(f"{root}: in use by another sweep ({holder or 'holder unknown'}); wait for it to "
                           f"finish or choose another --out folder") from None
    started = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()} since {started}\n".encode(), 0)
    return fd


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
    """Append-only access to one results folder (use :meth:`open`; close it, or use it as a context
    manager, to release its lock)."""

    def __init__(self, root: Path, config: dict, records: list[dict], *, lock_fd: int | None = None,
                 created: tuple[Path, ...] = (), config_created: bool = False, lock_created: bool = False):
        self.root = root
        self.config = config
        self._records = records
        self._done = {r.get("run_id") for r in records}
        self._lock_fd = lock_fd
        self._created = created            # folders this store made (outermost first)
        self._config_created = config_created
        self._lock_created = lock_created

    @classmethod
    def open(cls, root: str | os.PathLike, config: dict, *, resume: bool,
             record_fields: dict[str, type] | None = None) -> "ResultsStore":
        """Create or reopen a store for ``config`` (the full config.json object), taking its lock.

        Args:
            root: The folder (created when missing).
            config: The configuration to store; sections :data:`COMPARED_SECTIONS` must equal the
                stored ones on resume.
            resume: Continue a store that has runs; without it such a store is refused.
            record_fields: On resume, the fields (name: JSON type) every stored record must carry
                (default :data:`RECORD_FIELDS` of a sweep record).

        Raises:
            MagslamError: another sweep holds the store; the folder has runs and ``resume`` is
                false; or ``resume`` is true and the stored configuration differs (the message
                names the first differing field), or config.json / a record is damaged. Nothing
                in the folder is changed when it raises.
        """
        root = Path(root)
        if root.exists() and not root.is_dir():
            raise MagslamError(f"{root}: exists and is not a folder")
        created = _make_dirs(root)
        lock_created = not (root / LOCK_NAME).exists()
        try:
            lock_fd = _lock(root)
        except BaseException:
            _remove_dirs(created)
            raise
        try:
            runs_path = root / "runs.jsonl"
            records, good, lines = _read_runs(runs_path)
            config_path = root / "config.json"
            config_created = not config_path.exists()
            if not resume:
                if records or (runs_path.exists() and runs_path.stat().st_size > 0):
                    raise MagslamError(f"{root}: already holds {len(records)} finished runs; pass --resume to "
                                       "continue that sweep or choose a new --out folder")
            elif config_path.exists():
                stored = _read_config(config_path)
                diff = _diff(_compared(stored), _compared(json.loads(json.dumps(config))))
                if diff:
                    raise MagslamError(f"{config_path}: cannot resume, the configuration differs at {diff} "
                                       "(stored vs requested); use the same options or a new --out folder")
                check_records(runs_path, records, lines, RECORD_FIELDS if record_fields is None else record_fields)
                _read_index(root / "figdata" / "index.json")
                if "created_utc" in stored and "created_utc" in config:    # the store's birth, not this call's
                    config = {**config, "created_utc": stored["created_utc"], "resumed_utc": config["created_utc"]}
            elif records:
                raise MagslamError(f"{config_path}: missing, cannot check that the runs in {runs_path} "
                                   "belong to this sweep; use a new --out folder")
            created += tuple(d for d in (root / "curves", root / "figdata") if not d.exists())
            for d in (root / "curves", root / "figdata"):
                d.mkdir(exist_ok=True)
                for folder in (d, *(sub for sub in d.iterdir() if sub.is_dir())):
                    remove_stale_temporaries(folder)    # left by a sweep that was killed mid-write
            if runs_path.exists() and runs_path.stat().st_size != good:
                os.truncate(runs_path, good)              # drop a torn last line before appending
            atomic_write_text(config_path, json.dumps(config, indent=2, sort_keys=True) + "\n")
        except BaseException:
            if lock_created:
                (root / LOCK_NAME).unlink(missing_ok=True)   # a refused store is left as it was found
            os.close(lock_fd)
            _remove_dirs(created)
            raise
        return cls(root, config, records, lock_fd=lock_fd, created=created,
                   config_created=config_created, lock_created=lock_created)

    def close(self) -> None:
        """Release the lock (the store stays as it is)."""
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None

    def discard(self) -> None:
        """Remove what this store created when it holds no record (a sweep that failed before its
        first record leaves no folder or lone config.json behind), then release the lock."""
        if self._records or self._lock_fd is None:
            self.close()
            return
        runs = self.root / "runs.jsonl"
        if runs.exists() and runs.stat().st_size == 0:
            runs.unlink()
        if self._config_created:
            (self.root / "config.json").unlink(missing_ok=True)
        for d in reversed(self._created):
            if d.name in ("curves", "figdata") and d.parent == self.root:
                shutil.rmtree(d, ignore_errors=True)
        if self._lock_created:
            (self.root / LOCK_NAME).unlink(missing_ok=True)
        self.close()
        _remove_dirs(tuple(d for d in self._created if d.name not in ("curves", "figdata") or d.parent != self.root))

    def __enter__(self) -> "ResultsStore":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        self.close()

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
        index = _read_index(index_path)
        index[inner] = meta
        atomic_write_text(index_path, json.dumps(index, indent=2, sort_keys=True) + "\n")
        return rel

    def append(self, record: dict) -> None:
        """Append one record as a single write of a full line, then fsync (:meth:`append_many`).

        Raises:
            MagslamError: the run id already has a record.
        """
        self.append_many([record])

    def append_many(self, records: list[dict]) -> None:
        """Append records (a finished batch's) as one write of their full lines, then one fsync.

        Every line is encoded and every run id checked before anything is written: a record that
        cannot be written (a duplicate id, a value JSON cannot hold) leaves the file as it was. A
        sweep writes a batch's records together once their curve files are written, one fsync a
        batch instead of one a record (a 100-seed sweep has 1400 records and three batches).

        Raises:
            MagslamError: a run id already has a record (or appears twice in ``records``).
        """
        if not records:
            return
        ids = [r.get("run_id") for r in records]
        for rid in ids:
            if rid in self._done or ids.count(rid) > 1:
                raise MagslamError(f"{self.root / 'runs.jsonl'}: run {rid} already recorded")
        data = b"".join((json.dumps(r, sort_keys=False, allow_nan=False) + "\n").encode("utf-8") for r in records)
        path = self.root / "runs.jsonl"
        try:
            fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
            try:
                view = memoryview(data)
                while view:                              # one write for a regular file, practically always
                    view = view[os.write(fd, view):]
                os.fsync(fd)
            finally:
                os.close(fd)
        except OSError as exc:
            raise OSError(exc.errno, exc.strerror, str(path)) from None
        self._records.extend(records)
        self._done.update(ids)


def _make_dirs(root: Path) -> tuple[Path, ...]:
    """Create ``root`` and its missing parents; the folders made, outermost first."""
    missing = []
    p = root
    while not p.exists():
        missing.append(p)
        if p.parent == p:
            break
        p = p.parent
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror, str(root)) from None
    return tuple(reversed(missing))


def _remove_dirs(dirs: tuple[Path, ...]) -> None:
    """Remove folders that :func:`_make_dirs` made, innermost first, where they are empty."""
    for d in reversed(dirs):
        try:
            d.rmdir()
        except OSError:
            return


def _write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    with atomic_write(path, "wb", clean=False) as fh:   # the store cleans its folders once, at open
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
    config = _read_config(config_path)
    records, _ = read_runs(root / "runs.jsonl")
    return config, records
