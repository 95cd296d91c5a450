"""Reading a sweep results store (``DIR/config.json``, ``DIR/runs.jsonl``, ``curves/``, ``figdata/``).

The layout and the run record keys are fixed in docs/CONTRACTS.md ("Sweep results store"). The
report reads only the record keys listed there. ``runs.jsonl`` is appended one full line at a time,
so a crash can leave a torn last line: it is skipped (and noted), while a malformed line anywhere
else is an error naming the file and line. When a ``run_id`` appears twice (a resumed sweep), the
last record wins.

Figure data (``DIR/figdata/*.npz``, one file per run) is read by :func:`load_figdata`, which
accepts these arrays (all optional except ``occupancy``):

- ``run_id`` (0-d str) or ``mode``, ``recording``, ``seed``, ``hijack_index``: which run; without
  them the file name stem is taken as the run id (``:`` may be written as ``_``).
- ``occupancy`` (H, W) final log-odds map; ``occupancy_at_hijack`` (H, W) the map when the hijack
  happened (background of the particle panels; the sweep writes it, the final map is used when
  an older store lacks it).
- ``grid`` = (origin_x, origin_y, cell_size) [m] (required).
- ``snapshot_iterations`` (k,) with ``snapshots`` (k, n, 3), or one array ``particles_<it>``
  (n, 3) per iteration when the counts differ: particle poses after the hijack, map frame.
- ``truth_poses`` (k, 3): ground-truth pose at each snapshot iteration, map frame;
  ``estimates`` (k, 3): the filter estimate then.
- ``trajectory`` (T, 3) estimate and ``reference`` (T, 3) reference poses, map frame;
  ``hijack_entry`` (0-d) the row of the hijack in them (where the robot reappears).
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from magslam_warp.errors import MagslamError, input_error
from magslam_warp.io import load_recording
from magslam_warp.npz_check import check_npz
from magslam_warp.runs_file import read_runs_file

REQUIRED_KEYS = ("run_id", "recording", "seed", "mode", "hijack_index")
NUMBER_KEYS = ("reloc_budget", "hijack_s_m", "post_hijack_median_error_m", "final_position_error_m",
               "final_yaw_error_deg", "ate_m", "map_consistency")
"""Optional record values the report computes with: a number or null."""


def _shown(value) -> str:
    """A record value for a message, cut short (a damaged store may hold megabytes in one value)."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _value_problem(key: str, value) -> str | None:
    """What is wrong with an optional record value the report reads, or None."""
    if value is None:
        return None
    if key == "loop_closed" and not isinstance(value, bool):
        return "true, false or null"
    if key == "iterations_to_relocalize" and (isinstance(value, bool) or not isinstance(value, int) or value < 0):
        return "an integer >= 0 or null"
    if key in NUMBER_KEYS and (isinstance(value, bool) or not isinstance(value, (int, float))):
        return "a number or null"
    return None


@dataclass
class Store:
    """A results store read into memory.

    Attributes:
        path: The store directory.
        config: ``config.json`` as a dict (empty when the file is missing, see ``notes``).
        records: Run records in file order, one per ``run_id`` (the last one wins).
        notes: Things the reader tolerated (torn last line, duplicate ids, missing config).
    """

    path: Path
    config: dict
    records: list[dict]
    notes: list[str] = field(default_factory=list)


def _parse_records(path: Path, notes: list[str]) -> list[dict]:
    runs = read_runs_file(path)
    if runs.torn_line is not None:
        notes.append(f"{path}:{runs.torn_line}: torn last line ignored")
    by_id: dict[str, dict] = {}
    for number, record in zip(runs.lines, runs.records):
        missing = [k for k in REQUIRED_KEYS if k not in record]
        if missing:
            raise input_error(path, f"run record lacks {', '.join(missing)}", line=number)
        for key in ("seed", "hijack_index"):
            if isinstance(record[key], bool) or not isinstance(record[key], int):
                raise input_error(path, f"run record {key} must be an integer, got {_shown(record[key])}", line=number)
        for key in ("run_id", "recording", "mode"):
            if not isinstance(record[key], str) or not record[key]:
                raise input_error(path, f"run record {key} must be a non-empty string, got {_shown(record[key])}",
                                  line=number)
        for key in ("loop_closed", "iterations_to_relocalize", *NUMBER_KEYS):
            problem = _value_problem(key, record.get(key))
            if problem:
                raise input_error(path, f"run record {key} must be {problem}, got {_shown(record[key])}", line=number)
        if record["run_id"] in by_id:
            notes.append(f"{path}:{number}: run {record['run_id']} recorded again; the later record is used")
            del by_id[record["run_id"]]
        by_id[record["run_id"]] = record
    return list(by_id.values())


def load_store(store_dir) -> Store:
    """Read a results store.

    Args:
        store_dir: The sweep's output directory.

    Returns:
        The store with its configuration and records.

    Raises:
        MagslamError: The directory is missing, has no ``runs.jsonl``, holds no run records, or a
            file in it is malformed.
    """
    root = Path(store_dir)
    if not root.is_dir():
        raise MagslamError(f"{root}: no such results store (not a directory)")
    runs = root / "runs.jsonl"
    config_path = root / "config.json"
    if not runs.is_file():
        raise MagslamError(f"{root}: not a results store (no runs.jsonl; run `magslam-warp sweep` first)")
    notes: list[str] = []
    config: dict = {}
    if config_path.is_file():
        try:
            config = json.loads(config_path.read_text(encoding="utf-8"))
        except ValueError as exc:
            raise input_error(config_path, f"malformed JSON ({exc})") from None
        if not isinstance(config, dict):
            raise input_error(config_path, "expected a JSON object")
    else:
        notes.append(f"{config_path}: missing; configuration details are not reported")
    records = _parse_records(runs, notes)
    if not records:
        raise MagslamError(f"{runs}: no run records (the sweep has not finished any run)")
    return Store(path=root, config=config, records=records, notes=notes)


def load_curve(store: Store, record: dict) -> dict[str, np.ndarray] | None:
    """The post-hijack error curve of a run (``iteration``, ``position_error_m``, ``yaw_error_deg``).

    Returns:
        The arrays, or None when the record names no curve, names a path outside the store's
        ``curves/`` folder (records are untrusted: a path there could name a FIFO or any file), or
        its file is missing, not a regular file or unreadable.
    """
    rel = record.get("curve")
    if not rel or not isinstance(rel, str):
        return None
    folder = (store.path / "curves").resolve()
    path = (store.path / rel).resolve()
    if path.parent != folder or not path.is_file():
        return None
    try:
        check_npz(path)                      # np.load allocates a member's declared shape first
        with np.load(path, allow_pickle=False) as data:
            out = {k: np.asarray(data[k], dtype=np.float64) for k in ("iteration", "position_error_m")}
            out["yaw_error_deg"] = (np.asarray(data["yaw_error_deg"], dtype=np.float64)
                                    if "yaw_error_deg" in data else np.full_like(out["position_error_m"], np.nan))
    except (OSError, KeyError, ValueError, MagslamError):
        return None
    return out


@dataclass
class FigData:
    """Figure data of one run (see the module docstring for the file's arrays).

    Attributes:
        path: The ``.npz`` file.
        run_id: Run id (from the file or its name).
        mode: Filter mode ("" when unknown).
        recording: Recording name ("" when unknown).
        seed: Seed (None when unknown).
        hijack_index: Hijack index (None when unknown).
        occupancy: Final log-odds map, (H, W).
        occupancy_at_hijack: Map at the hijack, (H, W), or None.
        grid: Object with ``origin_x``, ``origin_y``, ``cell_size`` [m].
        snapshots: Iteration after the hijack -> particle poses (n, 3), map frame.
        truth_poses: Iteration -> ground-truth pose (3,), map frame.
        estimates: Iteration -> estimate (3,), map frame.
        trajectory: Estimated poses (T, 3) or None.
        reference: Reference poses (T, 3) or None.
        hijack_entry: Schedule entry (row of ``trajectory``) of the hijack, or None.
    """

    path: Path
    run_id: str
    mode: str
    recording: str
    seed: int | None
    hijack_index: int | None
    occupancy: np.ndarray
    occupancy_at_hijack: np.ndarray | None
    grid: SimpleNamespace
    snapshots: dict[int, np.ndarray]
    truth_poses: dict[int, np.ndarray]
    estimates: dict[int, np.ndarray]
    trajectory: np.ndarray | None
    reference: np.ndarray | None
    hijack_entry: int | None = None


_RUN_ID = re.compile(r"^(?P<rec>.+)[:_]s(?P<seed>\d+)[:_]h(?P<h>\d+)[:_](?P<mode>laser\+mag|laser|mag)$")


def _scalar(data, key, cast, default=None):
    if key not in data:
        return default
    value = np.asarray(data[key])
    return cast(value.item() if value.ndim == 0 else value.ravel()[0])


def _read_figdata(path: Path) -> FigData:
    check_npz(path)                          # np.load allocates a member's declared shape first
    with np.load(path, allow_pickle=False) as data:
        if "occupancy" not in data:
            raise input_error(path, "figure data lacks the 'occupancy' map")
        run_id = _scalar(data, "run_id", str, path.stem)
        parsed = _RUN_ID.match(run_id) or _RUN_ID.match(path.stem)
        guess = parsed.groupdict() if parsed else {}
        if "grid" not in data:
            raise input_error(path, "figure data lacks 'grid' (origin_x, origin_y, cell_size)")
        ox, oy, cs = (float(v) for v in np.asarray(data["grid"], dtype=np.float64).ravel()[:3])
        snaps: dict[int, np.ndarray] = {}
        iters = np.asarray(data["snapshot_iterations"]).astype(int).ravel() if "snapshot_iterations" in data else None
        if iters is not None and "snapshots" in data:
            for i, arr in zip(iters, np.asarray(data["snapshots"])):
                snaps[int(i)] = np.asarray(arr, dtype=np.float64)
        for key in data.files:
            m = re.fullmatch(r"particles_(\d+)", key)
            if m:
                snaps[int(m.group(1))] = np.asarray(data[key], dtype=np.float64)

        def per_iteration(key):
            if key not in data or iters is None:
                return {}
            return {int(i): np.asarray(p, dtype=np.float64) for i, p in zip(iters, np.asarray(data[key]))}

        seed = _scalar(data, "seed", int, int(guess["seed"]) if "seed" in guess else None)
        hidx = _scalar(data, "hijack_index", int, int(guess["h"]) if "h" in guess else None)
        return FigData(
            path=path, run_id=run_id, mode=_scalar(data, "mode", str, guess.get("mode", "")),
            recording=_scalar(data, "recording", str, guess.get("rec", "")), seed=seed, hijack_index=hidx,
            occupancy=np.asarray(data["occupancy"], dtype=np.float64),
            occupancy_at_hijack=(np.asarray(data["occupancy_at_hijack"], dtype=np.float64)
                                 if "occupancy_at_hijack" in data else None),
            grid=SimpleNamespace(origin_x=ox, origin_y=oy, cell_size=cs),
            snapshots=dict(sorted(snaps.items())), truth_poses=per_iteration("truth_poses"),
            estimates=per_iteration("estimates"),
            trajectory=np.asarray(data["trajectory"], dtype=np.float64) if "trajectory" in data else None,
            reference=np.asarray(data["reference"], dtype=np.float64) if "reference" in data else None,
            hijack_entry=_scalar(data, "hijack_entry", int),
        )


def load_figdata(store: Store) -> tuple[list[FigData], list[str]]:
    """Read every ``figdata/*.npz`` of the store.

    Returns:
        (figure data sorted by file name, notes on files that could not be read).
    """
    folder = store.path / "figdata"
    out: list[FigData] = []
    notes: list[str] = []
    for path in sorted(folder.glob("*.npz")) if folder.is_dir() else []:
        try:
            out.append(_read_figdata(path))
        except MagslamError as exc:
            notes.append(str(exc))
        except (OSError, ValueError, KeyError) as exc:
            notes.append(f"{path}: unreadable figure data ({exc})")
    return out, notes


def load_store_recordings(store: Store) -> tuple[dict, list[str]]:
    """Load the store's recordings (for the path lengths, Fig. 2 and the duplicate check).

    Paths are taken from ``config.json`` (or the records' ``recording_path``), as given or
    relative to the store or its parent. A recording that cannot be found or read is skipped
    with a note: the report still stands on the records.

    Returns:
        (name -> Recording, notes).
    """
    entries = store.config.get("recordings") or []
    if isinstance(entries, dict):
        entries = [dict(v, name=k) if isinstance(v, dict) else {"name": k, "path": v} for k, v in entries.items()]
    if not entries:
        seen: dict[str, dict] = {}
        for r in store.records:
            if r.get("recording_path"):
                seen.setdefault(r["recording"], {"name": r["recording"], "path": r["recording_path"]})
        entries = list(seen.values())
    out, notes = {}, []
    for entry in entries:
        if not isinstance(entry, dict) or not entry.get("path"):
            continue
        rel = Path(entry["path"])
        candidates = [rel] if rel.is_absolute() else [rel, store.path / rel, store.path.parent / rel]
        path = next((p for p in candidates if p.is_file()), None)
        if path is None:
            notes.append(f"recording {entry['path']} not found (path lengths and the magnetic profile "
                         "are drawn without it)")
            continue
        try:
            kwargs = {"format": entry["format"]} if entry.get("format") else {}
            out[str(entry.get("name", path.stem))] = load_recording(path, **kwargs)
        except (MagslamError, OSError, TypeError, ValueError) as exc:
            notes.append(f"recording {path} not loaded: {exc}")
    return out, notes


@dataclass
class Profile:
    """The sweep's Fig. 2 data of one recording (``figdata/mag_profile/<name>.npz``).

    Used in place of the recording when its file cannot be found (a store analysed on another
    machine than the one that ran the sweep). It offers the few attributes of a Recording that
    the report reads: ``pose``, ``hijack``, ``has_mag``, ``mag_planar``, ``metadata``, ``pose_kind``.

    Attributes:
        name: Recording name.
        s_m: Distance along the reference path per step [m].
        mag_planar: Planar magnetic magnitude per step, sensor units.
        xy: Reference position per step [m] (NaN without poses).
        hijack: Hijack flag per step.
        metadata: ``{"mag_unit": ...}``.
        pose_kind: The recording's pose kind from ``config.json`` (None when unknown or no poses).
    """

    name: str
    s_m: np.ndarray
    mag_planar: np.ndarray
    xy: np.ndarray
    hijack: np.ndarray
    metadata: dict
    pose_kind: str | None

    @property
    def pose(self) -> np.ndarray | None:
        if not np.any(np.isfinite(self.xy)):
            return None
        return np.c_[self.xy, np.zeros(len(self.xy))]

    @property
    def has_mag(self) -> bool:
        return bool(np.any(np.isfinite(self.mag_planar)))


def load_profiles(store: Store) -> tuple[dict[str, Profile], list[str]]:
    """Read ``figdata/mag_profile/*.npz`` (written by the sweep for every recording).

    Returns:
        (name -> profile, notes on files that could not be read).
    """
    folder = store.path / "figdata" / "mag_profile"
    index_path = store.path / "figdata" / "index.json"
    try:
        index = json.loads(index_path.read_text(encoding="utf-8")) if index_path.is_file() else {}
    except ValueError:
        index = {}
    entries = store.config.get("recordings") or []
    pose_kinds = {e.get("name"): e.get("pose_kind") for e in entries if isinstance(e, dict)}
    out, notes = {}, []
    for path in sorted(folder.glob("*.npz")) if folder.is_dir() else []:
        meta = index.get(f"mag_profile/{path.name}", {}) if isinstance(index, dict) else {}
        name = str(meta.get("recording", path.stem)) if isinstance(meta, dict) else path.stem
        try:
            check_npz(path)
            with np.load(path, allow_pickle=False) as data:
                out[name] = Profile(
                    name=name, s_m=np.asarray(data["s_m"], np.float64), mag_planar=np.asarray(data["mag_planar"], np.float64),
                    xy=np.asarray(data["xy"], np.float64).reshape(-1, 2), hijack=np.asarray(data["hijack"], bool),
                    metadata={"mag_unit": str(meta.get("mag_unit", "") or "sensor units") if isinstance(meta, dict)
                              else "sensor units"},
                    pose_kind=pose_kinds.get(name))
        except MagslamError as exc:
            notes.append(f"unreadable magnetic profile: {exc}")
        except (OSError, KeyError, ValueError) as exc:
            notes.append(f"{path}: unreadable magnetic profile ({exc})")
    return out, notes


def sensor_fingerprint(recording) -> str | None:
    """SHA-256 of a recording's planar magnetic magnitudes (float64 bytes), for the duplicate check.

    Two files with the same magnetometer stream hold the same recording (written in two formats;
    time stamps, odometry and compass may differ between formats). Works on a
    :class:`Recording` and on a :class:`Profile` alike. Without magnetometer data the laser ranges
    are used; None when neither is available.
    """
    h = hashlib.sha256()
    mag = np.asarray(recording.mag_planar, dtype=np.float64)
    if np.any(np.isfinite(mag)):
        h.update(b"mag" + str(mag.shape).encode())
        h.update(np.ascontiguousarray(mag).tobytes())
        return h.hexdigest()
    ranges = getattr(recording, "ranges", None)
    if ranges is None:
        return None
    ranges = np.ascontiguousarray(np.asarray(ranges, dtype=np.float32))
    h.update(b"ranges" + str(ranges.shape).encode())
    h.update(ranges.tobytes())
    return h.hexdigest()


def same_data(recordings: dict) -> dict[str, str]:
    """Recordings that duplicate another one's sensor data: name -> the name kept (first by name).

    Pooled statistics count such a group once: runs on the same data with the same seeds are not
    independent trials.
    """
    first: dict[str, str] = {}
    out: dict[str, str] = {}
    for name in sorted(recordings):
        fp = sensor_fingerprint(recordings[name])
        if fp is None:
            continue
        if fp in first:
            out[name] = first[fp]
        else:
            first[fp] = name
    return out
