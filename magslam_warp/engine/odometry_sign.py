"""Odometry without a sign: each step's direction of travel decided by its scans.

A wheel-speed driver that reports the speed's magnitude (gazebo's diff-drive plugin computes
``v = sqrt(dx^2 + dy^2) / dt``; a CAN bus without the gear), or a log rebuilt from such speeds,
drives forward when the robot reverses. freiburg-079 is such a log: its odometry never moves
backwards (0 of 4791 steps), while its reference and its laser reverse in 168 steps (the range
straight ahead grows from 1.70 m to 3.10 m over scans 1384-1402 while the odometry drives 1.8 m
forward); with the sign of those steps taken from the reference, every seed of the particle design
ends at 0.10-0.12 m instead of 0.14-4.6 m, and with the signs this module takes from the scans at
0.102-0.116 m (10 seeds; BENCHMARKS.md, *Odometry without a sign*).

Odometry that moves backwards anywhere (by more than :data:`BACKWARD_TOLERANCE`, the rounding of
logged poses) has a sign, and it is used as logged: nothing here runs, the recording is returned
as it is. Odometry that never does carries the magnitude of each translation and its turn, not its
direction, and the laser decides: every step's scan pair is scored under the logged increment and
under the same increment reversed (``(-dx, -dy, dyaw)``: the robot backed along the same arc),
each at the best of a small window of headings (the odometry's own heading error;
:mod:`magslam_warp.kernels.odometry_sign`), and a step is reversed where the reversed move explains
more of the pair's readings than the logged one by ``FilterConfig.odometry_sign_margin`` of them
(a clear margin: a step too short to tell the two apart scores both alike and keeps its sign).
The test has power only where consecutive scans fit each other at the odometry's pose: where the
median scan pair agrees on less than half its readings at its logged move (:data:`TYPICAL_FIT`: a
log that scans every metre with odometry worse than the window) nothing is reversed.
Driving forward is the prior: a robot that never reverses loses nothing but the scoring's time.
Hijacked steps (their control carries nothing) and steps whose odometry fell silent
(``Recording.unobserved_motion``, which the gap search covers) keep theirs. Where only the speeds
lack the sign (a driver that integrates its poses with the sign but reports |v|: the exact
increments move backwards, the speed never does) the increments give it, and nothing is scored.

The decision is a property of the recording, computed once per recording object and device class
(:func:`~magslam_warp.devices.device_class`), on the device the filter runs on: the scoring is one
thread per (step, hypothesis, window pose) over every beam of the pair, which on one CPU thread
takes 2.8 s for freiburg-079 (4791 scans of 361 beams) and grows with scans x beams (about 12
minutes for a 3-hour log at 40 Hz with 1081 beams), and on a GPU a fraction of a second. Every run
of a batch, and every batch of the recording in a process, gets the same odometry. The scores are
kept in the recording's :func:`~magslam_warp.recording.derived_values`, which travel with it to a
sweep's worker processes and Ray tasks, so a sweep scores a recording once (in the sweep's own
process, before its first batch), not once per worker. The CPU and CUDA builds of the kernel round
differently (its exponentials and arc tangents), so the decision is the device class's, as every
record is; a decision of one class is never used for the other. ``FilterConfig.odometry_sign``
``"logged"`` turns it off.
"""

from __future__ import annotations

import dataclasses
import weakref
from dataclasses import dataclass

import numpy as np
import warp as wp

from magslam_warp.devices import device_class
from magslam_warp.engine.config import FilterConfig
from magslam_warp.kernels.odometry_sign import launch_sign_scores
from magslam_warp.recording import Recording, derived_values

BACKWARD_TOLERANCE = 1.0e-3
"""A step moves backwards when its forward increment is below minus this [m]: logged poses are
rounded (freiburg-079's never-reversing odometry has steps of -5e-5 m), a reversing robot moves
centimetres a step."""

RANGE_SIGMA = 0.03
"""Range noise [m] of the scan-to-scan agreement: a Hokuyo URG-04LX's stated accuracy (a SICK
LMS200's is better)."""

TURN_WINDOW = 0.02
"""Half-width [rad] of the headings each hypothesis is scored over (every :data:`TURN_STEP`): the
odometry's heading error over one step (GMapping's model allows 0.2 rad/m plus 0.2 rad/rad; a
step of a log scanned every 0.1 m turns its heading by less than this)."""

TURN_STEP = 0.005
"""Spacing [rad] of the heading window: 0.05 m at 10 m range."""

CHUNK_BYTES = 1 << 28
"""Most bytes of ranges one launch of the scoring reads (256 MB: 62,000 scans of 1081 beams, 1.1
million threads, more than a GPU holds at once): a long log is scored in pieces of consecutive
scans, so the device holds a piece, not the whole log, beside the engine."""

TYPICAL_FIT = 0.5
"""The scans decide only where the median scan pair, at its logged move, agrees on at least this
fraction of its readings: where consecutive scans do not fit at the odometry's own pose within the
window (its error over a step exceeds it: csail scans every metre and fits 0.11 of its readings at
the median step, fhw 0.44, seattle 0.65, freiburg-079 0.76, the simulated logs 0.93), the two
hypotheses both fit poorly and their difference is noise."""


@dataclass(frozen=True)
class SignDecision:
    """The scans' verdict on the sign of a recording's odometry.

    Attributes:
        signed: True where the odometry moves backwards somewhere: it has a sign, nothing is scored.
        reversed: Steps whose translation the scans reverse, (steps,) bool.
        margin: Per step, (reversed score - logged score) / the pair's valid readings, (steps,)
            float64; 0 where not scored.
        typical_fit: The median scored step's logged-move score / its valid readings (NaN where
            nothing was scored: no scan pair, none with a valid reading, or beams not evenly spaced);
            below :data:`TYPICAL_FIT` nothing is reversed.
        uneven_beams: True where nothing was scored because the beams are not evenly spaced
            (:func:`even_beams`; the kernel takes them as evenly spaced).
    """

    signed: bool
    reversed: np.ndarray
    margin: np.ndarray
    typical_fit: float = float("nan")
    uneven_beams: bool = False

    def summary(self) -> str:
        """One line for a report."""
        if self.signed:
            return "the odometry moves backwards: its sign is used as logged"
        if np.isnan(self.typical_fit):
            why = " (its beams are not evenly spaced)" if self.uneven_beams else ""
            return f"the odometry never moves backwards, and no scan pair can tell{why}: its sign is used as logged"
        if not self.typical_fit >= TYPICAL_FIT:
            return (f"the odometry never moves backwards, but its scans cannot tell (the median scan pair fits "
                    f"its logged move on {self.typical_fit:.2f} of its readings): its sign is used as logged")
        steps = np.flatnonzero(self.reversed)
        first = f" (first {int(steps[0])})" if steps.size else ""
        return (f"the odometry never moves backwards: {steps.size} step(s){first} reversed where the scans "
                "fit the reversed move clearly better")


def moves_backwards(recording: Recording) -> bool:
    """Whether the recording's odometry moves backwards (by more than :data:`BACKWARD_TOLERANCE`) in
    any step that is not a hijack's."""
    dx = recording.odometry_increments()[:, 0].astype(np.float64)
    keep = ~recording.hijack
    keep[0] = False
    return bool(np.any(dx[keep] < -BACKWARD_TOLERANCE))


def even_beams(recording: Recording) -> tuple[float, float] | None:
    """(angle of beam 0, spacing) [rad] where the beams are evenly spaced (to a thousandth of the
    spacing), else None."""
    a = recording.beam_angles.astype(np.float64)
    if a.size < 2:
        return None
    step = (a[-1] - a[0]) / (a.size - 1)
    if not step > 0 or np.max(np.abs(np.diff(a) - step)) > 1e-3 * step + 1e-6:
        return None
    return float(a[0]), float(step)


def score_class(device=None) -> str:
    """``"cuda"`` or ``"cpu"``: the device class (:func:`~magslam_warp.devices.device_class`) whose
    decision a filter on ``device`` (a Warp device or its name; None: the CPU) uses."""
    return "cpu" if device is None else device_class(wp.get_device(device).alias)


def sign_scores(recording: Recording, device=None) -> tuple[np.ndarray, np.ndarray]:
    """Per step, the best window score of the logged and the reversed move, (steps, 2) float64, and
    the pair's valid readings, (steps,) float64 (step 0: 0).

    Computed once per recording object and device class on ``device`` (None: the CPU), kept in
    :func:`~magslam_warp.recording.derived_values` (:mod:`magslam_warp.kernels.odometry_sign`);
    scans of more than :data:`CHUNK_BYTES` of ranges are scored in pieces (:func:`step_pieces`),
    each thread's arithmetic the same.
    """
    cached = derived_values(recording).get(scores_key(device))
    if cached is not None:
        return cached
    best = np.zeros((recording.step_count, 2), np.float64)
    if even_beams(recording) is not None:
        increments = np.ascontiguousarray(recording.odometry_increments(), np.float32)
        for a, b in step_pieces(recording):
            best[a:b] = piece_scores(recording, a, b, device, increments)
    return keep_scores(recording, best, device)


def scores_key(device=None) -> tuple[str, str]:
    """The key of the scores of ``device``'s class (None: the CPU) in the recording's
    :func:`~magslam_warp.recording.derived_values`."""
    return ("odometry_sign.scores", score_class(device))


def needs_scores(recording: Recording, config: FilterConfig, device=None) -> bool:
    """Whether :func:`motion_recording` would score ``recording``'s scans on ``device``'s class and
    they are not kept yet (a sweep may score the pieces of many recordings at once)."""
    return (config.odometry_sign == "auto" and scores_key(device) not in derived_values(recording)
            and recording.has_laser and recording.step_count > 1 and even_beams(recording) is not None
            and unsigned_speeds(recording) is None and not moves_backwards(recording))


def step_pieces(recording: Recording, parts: int = 1, chunk_bytes: int = CHUNK_BYTES) -> list[tuple[int, int]]:
    """Steps ``a..b-1`` the scoring takes a launch (scans ``a-1..b-1``), at most ``chunk_bytes`` of
    ranges each and at least ``parts`` of them where there are as many steps; nothing for one scan."""
    n = recording.step_count
    rows = max(1, int(chunk_bytes) // max(1, recording.beam_count * recording.ranges.itemsize) - 1)
    size = max(1, min(rows, -(-(n - 1) // max(1, int(parts)))))
    return [(a, min(n, a + size)) for a in range(1, n, size)]


def piece_scores(recording: Recording, a: int, b: int, device=None, increments: np.ndarray | None = None) -> np.ndarray:
    """The kernel's scores of steps ``a..b-1`` (1 <= a < b), the best of each hypothesis' window,
    (b - a, 2) float64, from scans ``a-1..b-1`` on ``device`` (None: the CPU); ``increments`` the
    recording's ``odometry_increments()`` as float32 where the caller has them."""
    device = wp.get_device("cpu" if device is None else device)
    beams = even_beams(recording)
    if increments is None:
        increments = np.ascontiguousarray(recording.odometry_increments(), np.float32)
    turns = np.arange(-TURN_WINDOW, TURN_WINDOW + TURN_STEP / 2, TURN_STEP, dtype=np.float32)
    scores = wp.zeros((b - a + 1, 2, turns.size), dtype=wp.float32, device=device)
    # on the CPU views of the recording's own arrays (float32, C-contiguous), not copies
    launch_sign_scores(wp.array(recording.ranges[a - 1:b], dtype=wp.float32, device=device, copy=not device.is_cpu),
                       wp.array(increments[a - 1:b], dtype=wp.float32, device=device, copy=not device.is_cpu),
                       wp.array(turns, dtype=wp.float32, device=device), wp.zeros(1, dtype=wp.float32, device=device),
                       scores, angle_min=beams[0], angle_step=beams[1], range_min=recording.range_min,
                       range_max=recording.range_max, laser_offset=recording.laser_offset, sigma=RANGE_SIGMA,
                       device=device)
    return scores.numpy()[1:].max(axis=2).astype(np.float64)


def keep_scores(recording: Recording, best: np.ndarray, device=None) -> tuple[np.ndarray, np.ndarray]:
    """Keep ``best`` ((steps, 2) float64, :func:`piece_scores` of every piece; row 0 zero) as the
    recording's scores of ``device``'s class, with the pairs' valid readings; returns what
    :func:`sign_scores` returns."""
    r = recording.ranges
    valid = (np.isfinite(r) & (r > np.float32(recording.range_min)) & (r < np.float32(recording.range_max))).sum(1)
    pairs = np.zeros(recording.step_count, np.float64)
    pairs[1:] = valid[1:] + valid[:-1]
    best = np.array(best, np.float64)
    best.flags.writeable = False
    pairs.flags.writeable = False
    memo = derived_values(recording)
    memo[scores_key(device)] = (best, pairs)
    return memo[scores_key(device)]


def decide_signs(recording: Recording, margin: float, device=None) -> SignDecision:
    """The sign of each step's translation, as the scans see it (see the module docstring).

    Args:
        recording: The recording.
        margin: The reversed move must explain this fraction of the scan pair's valid readings
            more than the logged one (``FilterConfig.odometry_sign_margin``).
        device: The Warp device the scans are scored on (None: the CPU); the decision is its
            device class's (:func:`sign_scores`).
    """
    n = recording.step_count
    none = np.zeros(n, bool)
    if moves_backwards(recording):
        return SignDecision(True, none, np.zeros(n))
    if not recording.has_laser:
        return SignDecision(False, none, np.zeros(n))
    if even_beams(recording) is None:       # nothing is scored: a fit of 0 would be measured on nothing
        return SignDecision(False, none, np.zeros(n), uneven_beams=True)
    best, pairs = sign_scores(recording, device)
    fraction = np.where(pairs > 0, (best[:, 1] - best[:, 0]) / np.maximum(pairs, 1.0), 0.0)
    scored = ~recording.hijack & np.all(recording.unobserved_motion == 0, axis=1)
    scored[0] = False
    fraction[~scored] = 0.0
    # without one valid reading in any scored pair there is no fit to measure (not a fit of 0)
    typical = (float(np.median(best[scored, 0] / np.maximum(pairs[scored], 1.0))) if np.any(pairs[scored] > 0)
               else float("nan"))
    if not typical >= TYPICAL_FIT:
        return SignDecision(False, none, fraction, typical)
    return SignDecision(False, scored & (fraction > margin), fraction, typical)


def unsigned_speeds(recording: Recording) -> np.ndarray | None:
    """The steps whose speed lacks the sign the odometry's own poses have, or None.

    A driver may integrate its poses with the sign and report the speed's magnitude (gazebo's
    diff-drive plugin): the recording's exact increments (``Recording.odometry``) then move
    backwards where its control's speed never does. Only then: the steps whose increment moves
    backwards (by more than :data:`BACKWARD_TOLERANCE`) while their speed is positive.
    """
    if recording.odometry is None:
        return None
    keep = ~recording.hijack
    keep[0] = False
    speed = recording.control[:, 1]
    if np.any(speed[keep] < 0):
        return None
    back = keep & (recording.odometry[:, 0] < -BACKWARD_TOLERANCE) & (speed > 0)
    return back if back.any() else None


def with_signs(recording: Recording, reverse: np.ndarray, increments: bool = True) -> Recording:
    """``recording`` with the translation of the ``reverse`` steps driven backwards: the speed
    negated (the arc of (dt, -v, w) is the arc of (dt, v, w) with its translation negated) and, where
    it keeps them and ``increments``, the exact increments' (dx, dy) negated. Without a reversed step:
    ``recording`` itself."""
    reverse = np.asarray(reverse, bool)
    if not reverse.any():
        return recording
    control = recording.control.copy()
    control[reverse, 1] = -control[reverse, 1]
    odometry = recording.odometry
    if recording.odometry is not None and increments:
        odometry = recording.odometry.copy()
        odometry[reverse, :2] = -odometry[reverse, :2]
    return dataclasses.replace(recording, control=control, odometry=odometry)


_SIGNED: "weakref.WeakKeyDictionary[Recording, dict]" = weakref.WeakKeyDictionary()


def motion_recording(recording: Recording, config: FilterConfig, device=None) -> Recording:
    """The recording whose odometry the filter composes, with ``config.odometry_sign`` ``"auto"``:
    ``recording`` with its speeds signed by its own increments where only the speeds lack the sign
    (:func:`unsigned_speeds`), else with the scans' signs where its odometry has none
    (:func:`decide_signs`, scored on ``device``; None: the CPU), else ``recording`` itself; with
    ``"logged"``, ``recording`` itself. The same object for the same recording, margin and device
    class (the engine and the memory planner size the same grid), and the signed recording is its
    own motion recording (its odometry has a sign now: nothing is scored again).
    """
    if config.odometry_sign != "auto":
        return recording
    done = _SIGNED.setdefault(recording, {})
    key = (float(config.odometry_sign_margin), score_class(device))
    if key not in done:
        speeds = unsigned_speeds(recording)
        signed = (with_signs(recording, speeds, increments=False) if speeds is not None
                  else with_signs(recording, decide_signs(recording, key[0], device).reversed))
        done[key] = None if signed is recording else signed     # never a strong reference to the key
        if signed is not recording:
            _SIGNED.setdefault(signed, {})[key] = None
    return recording if done[key] is None else done[key]
