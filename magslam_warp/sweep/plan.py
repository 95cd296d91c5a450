"""The experiment plan of a sweep: its configuration, the recordings it covers and its runs.

A sweep crosses every recording with every seed, every hijack point and every filter mode; each
combination is one evaluated run with a stable ``run_id`` of the form
``<recording>:s<seed>:h<hijack index>:<mode>`` (for example ``hallway-elevator-mcap:s3:h0:laser+mag``).

Hijack points come in two kinds:

* **marked**: the recording's own hijack flags (steps > 0 with ``Recording.hijack`` set). One
  engine run per (seed, mode) consumes the whole recording with all its hijacks; it is evaluated
  once per hijack, so it yields one record per hijack (``hijack_index`` = order in the recording).
* **injected**: ``K`` hijacks cut into a continuous piece of recording (the whole recording, or its
  first segment when it has marked hijacks). With the ``solvable`` rule (the default) the points
  are chosen among those where the robot reappears on ground mapped before the hijack
  (:mod:`magslam_warp.sweep.solvable`: its true pose in mapped free space, most of its scans' end
  points on cells mapped before), ``K`` of them taken evenly by rank; a recording with none gets
  no runs and a one-line note. ``hijack_at`` names the points instead (reappearance steps). With
  the ``even`` rule, for ``S`` steps in the piece and a gap of ``G`` steps,
  hijack ``k`` (0-based) is at step ``h_k = round((k + 1) * (S - G) / (K + 1))``: the points split
  the ``S - G`` steps that can precede a gap evenly. The run consumes steps ``[0, h)`` and
  ``[h + G, S)``: the ``G`` steps after ``h`` are dropped and the robot reappears at step
  ``h + G`` with its hijack flag set on that schedule entry. Pre-hijack mapping is shared: per
  (seed, mode) one un-hijacked *parent* run consumes all ``S`` steps, and each hijack point is a
  *fork* of it at schedule entry ``h`` (``fork_of`` / ``fork_at`` of the engine's ``RunSpec``).
  The parent is not itself a record; it is the reference trajectory when the recording has no
  poses (see :mod:`magslam_warp.evaluation.metrics`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from magslam_warp.engine import FilterConfig
from magslam_warp.errors import MagslamError
from magslam_warp.evaluation.metrics import HOLD_STEPS, POSITION_THRESHOLD_M, YAW_THRESHOLD_DEG
from magslam_warp.io import EXTENSIONS, detect_format, format_from_extension, is_gzip_name
from magslam_warp.io.reference import is_reference_file
from magslam_warp.modes import MAG, MODES, PAPER_MODES, missing_sensor
from magslam_warp.recording import Recording
from magslam_warp.sweep.solvable import DEFAULT_WINDOW, PointScorer, SolvableRule, spread_points

HIJACK_RULES = ("solvable", "even")
RECORDING_SUFFIXES = tuple(EXTENSIONS)
AUTO_INJECTED_POINTS = 3
MAX_SEEDS = 10_000
"""Most seeds of one sweep (checked before the seed list is made)."""


@dataclass(frozen=True)
class SweepConfig:
    """Everything that determines the runs and records of a sweep.

    Attributes:
        seeds: Filter seeds, passed unchanged to the engine (the CLI's ``--seeds N`` gives 0..N-1).
        hijacks: ``"marked"`` (the recordings' own hijacks), an int ``K`` (that many injected
            hijacks per recording), or ``"auto"``: marked where a recording has hijacks, else
            :data:`AUTO_INJECTED_POINTS` injected.
        hijack_gap: Steps dropped after each injected hijack (the robot reappears that many
            steps later) [steps]. Marked hijacks have gap 0.
        hijack_rule: How injected points are chosen: ``"solvable"`` (where the robot reappears on
            ground mapped before the hijack, see :mod:`magslam_warp.sweep.solvable`) or
            ``"even"`` (evenly spaced, whatever the ground).
        hijack_at: Reappearance steps of the injected hijacks, named (overrides the count and
            the rule's choice; every named point is still scored); None: chosen by the rule.
        solvable: The thresholds of the solvable rule.
        modes: Filter modes, each run once per (recording, seed, hijack point).
        filter: The engine's ``FilterConfig`` (particles, hijack particles, relocalization
            iterations, noise, map parameters).
        position_threshold_m: D: a run is relocalized while its position error is <= D [m].
        yaw_threshold_deg: A: ... and its yaw error is <= A [deg].
        hold_steps: H: ... for H consecutive post-hijack iterations [steps].
        reloc_grace_steps: Iterations allowed beyond ``filter.reloc_iterations`` for the start of
            the hold; None means ``hold_steps``.
        device: Engine device (``"auto"``, ``"cpu"``, ``"cuda:0"``, ...).
        out_dir: Results store directory (not part of the configuration compared on resume).
        batch_runs: Most engine runs in one batch (a parent and its forks stay together); None:
            as many as the device and host memory hold (:mod:`magslam_warp.sweep.schedule`).
        max_bytes: Device memory cap handed to the engine per batch [bytes]; None: engine default.
    """

    seeds: tuple[int, ...] = (0,)
    hijacks: str | int = "auto"
    hijack_gap: int = 100
    hijack_rule: str = "solvable"
    hijack_at: tuple[int, ...] | None = None
    solvable: SolvableRule = field(default_factory=SolvableRule)
    modes: tuple[str, ...] = PAPER_MODES
    filter: Any = field(default_factory=FilterConfig)
    position_threshold_m: float = POSITION_THRESHOLD_M
    yaw_threshold_deg: float = YAW_THRESHOLD_DEG
    hold_steps: int = HOLD_STEPS
    reloc_grace_steps: int | None = None
    device: str = "auto"
    out_dir: Path = Path("sweep-out")
    batch_runs: int | None = None
    max_bytes: int | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "seeds", tuple(int(s) for s in self.seeds))
        object.__setattr__(self, "modes", tuple(str(m) for m in self.modes))
        object.__setattr__(self, "out_dir", Path(self.out_dir))
        if not self.seeds:
            raise MagslamError("sweep: need at least one seed")
        if len(self.seeds) > MAX_SEEDS:
            raise MagslamError(f"sweep: at most {MAX_SEEDS} seeds, got {len(self.seeds)}")
        if len(set(self.seeds)) != len(self.seeds) or min(self.seeds) < 0:
            raise MagslamError(f"sweep: seeds must be distinct and >= 0, got {self.seeds}")
        if isinstance(self.hijacks, bool) or not (
                self.hijacks in ("auto", "marked") or (isinstance(self.hijacks, int) and self.hijacks >= 1)):
            raise MagslamError(f"sweep: hijacks must be 'auto', 'marked' or an int >= 1, got {self.hijacks!r}")
        if self.hijack_rule not in HIJACK_RULES:
            raise MagslamError(f"sweep: unknown hijack rule {self.hijack_rule!r} (known: {', '.join(HIJACK_RULES)})")
        if self.hijack_at is not None:
            at = tuple(sorted(int(s) for s in self.hijack_at))
            if not at or len(set(at)) != len(at) or at[0] < 1:
                raise MagslamError(f"sweep: --hijack-at needs distinct steps >= 1, got {self.hijack_at}")
            object.__setattr__(self, "hijack_at", at)
        if int(self.hijack_gap) < 0:
            raise MagslamError(f"sweep: hijack gap must be >= 0 steps, got {self.hijack_gap}")
        if not self.modes or len(set(self.modes)) != len(self.modes):
            raise MagslamError(f"sweep: modes must be distinct and non-empty, got {self.modes}")
        for mode in self.modes:
            if mode not in MODES:
                raise MagslamError(f"sweep: unknown mode {mode!r} (known: {', '.join(MODES)})")
        if not (self.position_threshold_m > 0 and self.yaw_threshold_deg > 0):
            raise MagslamError("sweep: position and yaw thresholds must be > 0")
        if int(self.hold_steps) < 1:
            raise MagslamError(f"sweep: hold steps must be >= 1, got {self.hold_steps}")
        if self.reloc_grace_steps is not None and int(self.reloc_grace_steps) < 0:
            raise MagslamError(f"sweep: relocalization grace must be >= 0, got {self.reloc_grace_steps}")
        if self.batch_runs is not None and (isinstance(self.batch_runs, bool) or int(self.batch_runs) < 1):
            raise MagslamError(f"sweep: batch runs must be >= 1, got {self.batch_runs}")

    @property
    def grace_steps(self) -> int:
        """Iterations past ``reloc_iterations`` in which the hold may still start."""
        return int(self.hold_steps if self.reloc_grace_steps is None else self.reloc_grace_steps)

    @property
    def reloc_budget(self) -> int:
        """Last post-hijack iteration at which a hold may start: reloc_iterations + grace."""
        return filter_reloc_iterations(self.filter) + self.grace_steps

    def thresholds(self) -> dict:
        """The thresholds as stored in every record."""
        return {"position_m": float(self.position_threshold_m), "yaw_deg": float(self.yaw_threshold_deg),
                "hold_steps": int(self.hold_steps)}

    def to_json(self) -> dict:
        """The configuration as plain JSON values (FilterConfig as a dict of its fields)."""
        flt = self.filter
        flt_json = dataclasses.asdict(flt) if dataclasses.is_dataclass(flt) else dict(vars(flt))
        return {
            "seeds": list(self.seeds), "hijacks": self.hijacks, "hijack_gap": int(self.hijack_gap),
            "hijack_rule": self.hijack_rule, "hijack_at": None if self.hijack_at is None else list(self.hijack_at),
            "solvable": self.solvable.to_json(),
            "modes": list(self.modes), "filter": _jsonable(flt_json),
            "thresholds": self.thresholds(), "reloc_grace_steps": self.grace_steps,
            "reloc_budget": self.reloc_budget, "device": self.device,
            "batch_runs": None if self.batch_runs is None else int(self.batch_runs),
            "max_bytes": self.max_bytes, "out_dir": str(self.out_dir),
        }


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    return value


# --- FilterConfig fields the sweep needs (one place, so a rename in the engine is one edit) ---
def filter_particles(flt) -> int:
    """Particles per run before any hijack."""
    return int(flt.particle_count)


def filter_hijack_particles(flt) -> int:
    """Particles per run after a hijack (the uniform reset)."""
    return int(flt.hijack_particle_count)


def filter_reloc_iterations(flt) -> int:
    """Iterations after a hijack that run without map updates."""
    return int(flt.reloc_iterations)


def filter_solvable_window(flt) -> int:
    """The solvable rule's default window [scans]: the filter's ``reloc_min_iterations`` (the fewest
    entries it relocalizes without map updates), or :data:`~magslam_warp.sweep.solvable.DEFAULT_WINDOW`
    where that is 0 (the particle design's minimum is in metres, ``reloc_min_travel``: how many scans
    it then runs frozen depends on when its cloud converges, and 60 scans keeps the points the
    entry minimum chose)."""
    n = int(flt.reloc_min_iterations)
    return n if n > 0 else DEFAULT_WINDOW


# --- recordings ---------------------------------------------------------------------------
@dataclass(frozen=True)
class RecordingSource:
    """One recording file of a sweep.

    Attributes:
        name: Unique name used in run ids: ``<stem>-<suffix>`` (``hallway-elevator-mcap``),
            prefixed with parent folder names when two files would share it.
        path: The file as given (relative paths stay relative).
        format: Format name from ``magslam_warp.io.detect_format`` (None: left to the loader).
        sha256: Hex digest of the file's bytes.
    """

    name: str
    path: str
    format: str | None
    sha256: str


def file_sha256(path: str | os.PathLike) -> str:
    """Hex sha256 of a file, read in 1 MiB blocks."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._+-]+", "-", text).strip("-") or "recording"


def is_recording_name(path: Path) -> bool:
    """Whether a file found in a folder is taken as a recording by its name (see :func:`discover_recordings`)."""
    return not path.name.startswith(".") and format_from_extension(path) is not None


def discover_recordings(paths: Sequence[str | os.PathLike]) -> list[RecordingSource]:
    """Every recording file in ``paths`` (files, or folders searched recursively), sorted by path.

    Files in folders are picked by suffix (:data:`RECORDING_SUFFIXES`, and CARMEN logs gzipped:
    ``.log.gz``, ``.clf.gz``), hidden files and the reference poses kept beside a log
    (``NAME_ref.txt`` next to ``NAME_raw.log.gz``) left out; a file named directly is always taken.
    Duplicates (the same file reached twice) are kept once.

    Raises:
        MagslamError: a path does not exist, or no recording was found.
    """
    files: list[Path] = []
    for raw in paths:
        p = Path(raw)
        if p.is_dir():
            files.extend(sorted(f for f in p.rglob("*") if is_recording_name(f) and f.is_file()
                                and not is_reference_file(f)))
        elif p.is_file():
            files.append(p)
        elif p.exists():
            raise MagslamError(f"{p}: not a regular file or folder (a FIFO or device would block the reader)")
        else:
            raise MagslamError(f"{p}: no such file or folder")
    seen: set[Path] = set()
    unique: list[Path] = []
    for f in files:
        key = f.resolve()
        if key not in seen:
            seen.add(key)
            unique.append(f)
    if not unique:
        raise MagslamError(f"no recordings ({' '.join(RECORDING_SUFFIXES)}) found in: "
                           + ", ".join(str(p) for p in paths))
    unique.sort(key=lambda f: str(f))
    names = _unique_names(unique)
    return [RecordingSource(name=n, path=str(f), format=detect_format(f), sha256=file_sha256(f))
            for n, f in zip(names, unique)]


def _unique_names(files: list[Path]) -> list[str]:
    """``<stem>-<suffix>`` (``csail_raw-log`` for ``csail_raw.log.gz``), prefixed with as many parent
    folders as it takes to be unique."""
    def name(f: Path, depth: int) -> str:
        inner = Path(f.stem) if is_gzip_name(f) else f
        base = inner.stem + ("-" + inner.suffix.lstrip(".").lower() if inner.suffix else "")
        parents = [p.name for p in f.resolve().parents][:depth][::-1]
        return _safe("-".join([*parents, base]))

    depth = [0] * len(files)
    for _ in range(64):
        names = [name(f, d) for f, d in zip(files, depth)]
        clash = {n for n in names if names.count(n) > 1}
        if not clash:
            return names
        depth = [d + 1 if n in clash else d for n, d in zip(names, depth)]
    return [f"{n}-{i}" for i, n in enumerate(names)]


# --- the plan -------------------------------------------------------------------------------
@dataclass(frozen=True)
class HijackPoint:
    """Where a run is evaluated.

    Attributes:
        index: hijack_index: order of the hijack in its run family.
        kind: ``"marked"`` or ``"injected"``.
        step: Recording step where the robot reappears (the first step after the hijack).
        entry: Schedule entry of that step in the evaluated run.
        gap: Steps dropped before ``step`` (0 for marked hijacks).
        score: How solvable the point is (:meth:`PointScore.to_json`), {} when not scored.
    """

    index: int
    kind: str
    step: int
    entry: int
    gap: int
    score: dict = field(default_factory=dict, compare=False)


@dataclass(frozen=True)
class PlannedRun:
    """One engine run.

    Attributes:
        key: Unique key within the sweep (``<recording>:s<seed>:<role>:<mode>``).
        seed: Filter seed.
        mode: Filter mode.
        schedule: Recording steps consumed, in order, int64.
        hijack: Hijack flag per schedule entry, bool.
        parent: Key of the run this one forks from (None: starts from step 0 itself).
        fork_at: Entries shared with the parent (0 without a parent).
        points: Hijack points evaluated on this run (empty for an injected-hijack parent).
    """

    key: str
    seed: int
    mode: str
    schedule: np.ndarray
    hijack: np.ndarray
    parent: str | None
    fork_at: int
    points: tuple[HijackPoint, ...]

    def run_ids(self, recording: str) -> list[str]:
        """The record ids this run yields."""
        return [run_id(recording, self.seed, p.index, self.mode) for p in self.points]


@dataclass(frozen=True)
class Family:
    """Runs that go into one engine batch together: a parent and its forks (or one marked run).

    Attributes:
        recording: Recording name.
        seed: Filter seed.
        mode: Filter mode.
        runs: The parent (if any) first, then the evaluated runs.
    """

    recording: str
    seed: int
    mode: str
    runs: tuple[PlannedRun, ...]

    @property
    def run_ids(self) -> list[str]:
        return [rid for r in self.runs for rid in r.run_ids(self.recording)]


@dataclass(frozen=True)
class RecordingPlan:
    """The plan for one recording.

    Attributes:
        source: The recording file.
        hijack_kind: ``"marked"`` or ``"injected"``.
        points: The hijack points (the same for every seed and mode).
        families: One per (seed, mode), seeds outer.
        note: Why the recording has no runs, or "" .
    """

    source: RecordingSource
    hijack_kind: str
    points: tuple[HijackPoint, ...]
    families: tuple[Family, ...]
    note: str = ""

    @property
    def run_ids(self) -> list[str]:
        return [rid for f in self.families for rid in f.run_ids]


def run_id(recording: str, seed: int, hijack_index: int, mode: str) -> str:
    """The stable id of one evaluated run."""
    return f"{recording}:s{int(seed)}:h{int(hijack_index)}:{mode}"


def injected_hijack_steps(step_count: int, count: int, gap: int) -> list[int]:
    """Steps ``h_k`` of ``count`` hijacks with ``gap`` dropped steps each (see the module doc).

    Raises:
        MagslamError: the piece is too short to hold that many distinct hijacks and the gap.
    """
    usable = step_count - gap
    if count < 1 or usable < count + 1:       # before the list is made: count comes from the user
        raise MagslamError(f"{count} hijacks with a gap of {gap} steps do not fit in {step_count} steps")
    steps = [int(round((k + 1) * usable / (count + 1))) for k in range(count)]
    if len(set(steps)) != count or steps[0] < 1 or steps[-1] + gap >= step_count:
        raise MagslamError(f"{count} hijacks with a gap of {gap} steps do not fit in {step_count} steps")
    return steps


def injected_fork(full: np.ndarray, entry: int, gap: int) -> tuple[np.ndarray, np.ndarray]:
    """The schedule and hijack flags of a fork whose robot vanishes for ``gap`` steps at ``entry``.

    Args:
        full: The parent's schedule (its steps, in order).
        entry: The fork's entry of the reappearance: the parent's first ``entry`` steps are kept.
        gap: Steps dropped after them (the robot moved with no data).

    Returns:
        ``full`` without entries ``entry .. entry + gap - 1``, and flags marking only its entry ``entry``.
    """
    schedule = np.concatenate([full[:entry], full[entry + gap:]])
    flags = np.zeros(schedule.size, bool)
    flags[entry] = True
    return schedule, flags


def usable_modes(recording: Recording, modes: Sequence[str]) -> tuple[str, ...]:
    """The ``modes`` the recording has the sensors for: a magnetic mode needs magnetometer readings,
    a laser mode needs scans."""
    return tuple(m for m in modes
                 if missing_sensor(m, has_laser=recording.has_laser, has_mag=recording.has_mag) is None)


def plan_recording(source: RecordingSource, recording: Recording, config: SweepConfig) -> RecordingPlan:
    """The runs of one recording (see the module doc for marked and injected hijacks).

    Modes the recording has no sensor for (``laser+mag`` on a log without a magnetometer) are left
    out with a note: they would repeat the laser runs.
    """
    modes = usable_modes(recording, config.modes)
    skipped = [m for m in config.modes if m not in modes]
    if not skipped:
        return _plan_recording(source, recording, config)
    sensors = "no magnetometer readings" if not recording.has_mag else "no laser scans"
    note = f"{sensors}: mode(s) {', '.join(skipped)} left out"
    if not modes:
        return RecordingPlan(source, "marked" if config.hijacks == "marked" else "injected", (), (), note=note)
    plan = _plan_recording(source, recording, dataclasses.replace(config, modes=modes))
    return dataclasses.replace(plan, note="; ".join(n for n in (note, plan.note) if n))


def _plan_recording(source: RecordingSource, recording: Recording, config: SweepConfig) -> RecordingPlan:
    marked = [int(s) for s in recording.hijack_steps if s > 0]
    kind = config.hijacks if config.hijack_at is None else len(config.hijack_at)
    if kind == "auto":
        kind = "marked" if marked else AUTO_INJECTED_POINTS
    families: list[Family] = []
    if kind == "marked":
        if not marked:
            return RecordingPlan(source, "marked", (), (), note="no marked hijacks")
        steps = np.arange(recording.step_count, dtype=np.int64)
        flags = recording.hijack.copy()
        flags[0] = False
        steps.flags.writeable = flags.flags.writeable = False    # shared by every seed and mode
        scorer = hijack_scorer(recording, recording.step_count, 0, config) if recording.pose is not None else None
        points = tuple(HijackPoint(k, "marked", s, s, 0, {} if scorer is None else scorer.score(s).to_json())
                       for k, s in enumerate(marked))
        for seed in config.seeds:
            for mode in config.modes:
                run = PlannedRun(f"{source.name}:s{seed}:marked:{mode}", seed, mode, steps, flags,
                                 None, 0, points)
                families.append(Family(source.name, seed, mode, (run,)))
        return RecordingPlan(source, "marked", points, tuple(families))

    piece = marked[0] if marked else recording.step_count     # a continuous piece: [0, piece)
    gap = int(config.hijack_gap)
    try:
        hs, scorer, note = _injected_entries(recording, piece, int(kind), gap, config)
    except MagslamError as exc:
        raise MagslamError(f"{source.path}: {exc}") from None
    if not hs:
        return RecordingPlan(source, "injected", (), (), note=note)
    points = tuple(HijackPoint(k, "injected", h + gap, h, gap, {} if scorer is None else scorer.score(h).to_json())
                   for k, h in enumerate(hs))
    full = np.arange(piece, dtype=np.int64)
    no_flags = np.zeros(piece, bool)
    # (schedule, flags) per point, shared by every seed and mode: plan memory is O(points x steps)
    forks = [injected_fork(full, p.entry, gap) for p in points]
    for shared in (full, no_flags, *(a for f in forks for a in f)):
        shared.flags.writeable = False
    for seed in config.seeds:
        for mode in config.modes:
            parent_key = f"{source.name}:s{seed}:parent:{mode}"
            runs = [PlannedRun(parent_key, seed, mode, full, no_flags, None, 0, ())]
            for p, (schedule, flags) in zip(points, forks):
                runs.append(PlannedRun(f"{source.name}:s{seed}:h{p.index}:{mode}", seed, mode,
                                       schedule, flags, parent_key, p.entry, (p,)))
            families.append(Family(source.name, seed, mode, tuple(runs)))
    return RecordingPlan(source, "injected", points, tuple(families), note=note)


def hijack_scorer(recording: Recording, piece: int, gap: int, config: SweepConfig) -> PointScorer:
    """The solvable-point scorer of a piece, with the filter's geometry (cell sizes, cast range)."""
    flt = config.filter
    window = config.solvable.window if config.solvable.window is not None else filter_solvable_window(flt)
    return PointScorer(recording, piece, gap, config.solvable, window, cell_size=float(flt.cell_size),
                       cast_range=min(float(flt.max_range), recording.range_max),
                       mag_cell_size=float(flt.mag_cell_size), mag_fill_radius=float(flt.mag_fill_radius),
                       min_tail=max(int(window), int(config.hold_steps)))


def _injected_entries(recording: Recording, piece: int, count: int, gap: int,
                      config: SweepConfig) -> tuple[list[int], PointScorer | None, str]:
    """Hijack entries h of the piece [0, piece), the scorer (None without poses) and a note."""
    if config.hijack_at is not None:
        hs = [s - gap for s in config.hijack_at]
        if hs[0] < 1 or config.hijack_at[-1] >= piece:
            raise MagslamError(f"--hijack-at steps must lie in {gap + 1}..{piece - 1} (gap {gap}, "
                               f"{piece} steps in the piece), got {list(config.hijack_at)}")
        scorer = hijack_scorer(recording, piece, gap, config) if recording.pose is not None else None
        return hs, scorer, ""
    if config.hijack_rule == "even":
        hs = injected_hijack_steps(piece, count, gap)
        scorer = hijack_scorer(recording, piece, gap, config) if recording.pose is not None else None
        return hs, scorer, ""
    if count < 1 or piece - gap < count + 1:   # the same refusal as the even rule, before any list is made
        raise MagslamError(f"{count} hijacks with a gap of {gap} steps do not fit in {piece} steps")
    if recording.pose is None:
        return [], None, ("no reference poses, so no solvable hijack point can be chosen "
                          "(name points with --hijack-at or use --hijack-rule even)")
    scorer = hijack_scorer(recording, piece, gap, config)
    eligible = scorer.eligible()
    rule = config.solvable
    if eligible.size == 0:
        need = f", magnetic coverage >= {rule.min_mag_coverage:g}" if rule.min_mag_coverage > 0 else ""
        return [], scorer, (f"no solvable hijack point (pose in mapped free space and >= "
                            f"{rule.min_mapped_fraction:g} of the scan end points on cells mapped before it{need})")
    hs = spread_points(eligible, count)
    note = "" if len(hs) == count else f"only {len(hs)} solvable hijack point(s) of {count} asked"
    return hs, scorer, note
