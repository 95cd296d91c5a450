"""Per-run bookkeeping of one schedule entry: who is active, relocalising, mapping, resampling.

The current entry index lives in a one-element device array that :func:`launch_advance`
increments at the end of every step, so a captured step can be replayed without host input.
Mode codes: bit 1 = laser scored, bit 2 = magnetic field scored (``laser`` 1, ``mag`` 2,
``laser+mag`` 3; :data:`magslam_warp.modes.MODE_BITS`).
"""

from __future__ import annotations

import warp as wp


@wp.kernel(enable_backward=False)
def begin_entry_kernel(entry: wp.array(dtype=wp.int32), length: wp.array(dtype=wp.int32),
                       start: wp.array(dtype=wp.int32), hijack: wp.array2d(dtype=wp.int32),
                       mode: wp.array(dtype=wp.int32), active: wp.array(dtype=wp.int32),
                       reset: wp.array(dtype=wp.int32), moving: wp.array(dtype=wp.int32),
                       laser_on: wp.array(dtype=wp.int32), mag_on: wp.array(dtype=wp.int32)):
    run = wp.tid()
    e = entry[0]
    a = int(0)
    if e < length[run] and e >= start[run]:
        a = 1
    r = int(0)
    if a == 1 and e > 0 and hijack[run, e] != 0:
        r = 1
    active[run] = a
    reset[run] = r
    moving[run] = a * (1 - r)
    laser_on[run] = a * (mode[run] & 1)
    mag_on[run] = a * ((mode[run] >> 1) & 1)


@wp.kernel(enable_backward=False)
def process_gate_kernel(entry: wp.array(dtype=wp.int32), active: wp.array(dtype=wp.int32),
                        reset: wp.array(dtype=wp.int32), reloc_left: wp.array(dtype=wp.int32),
                        schedule: wp.array2d(dtype=wp.int32), control: wp.array2d(dtype=wp.float32),
                        linear_update: float, angular_update: float, travel: wp.array(dtype=wp.vec2),
                        laser_on: wp.array(dtype=wp.int32), mag_on: wp.array(dtype=wp.int32),
                        process: wp.array(dtype=wp.int32), unobserved: wp.array(dtype=wp.vec2),
                        gap_linear: float, gap_angular: float, search: wp.array(dtype=wp.int32)):
    run = wp.tid()
    search[run] = 0
    if active[run] == 0:
        process[run] = 0
        return
    e = entry[0]
    step = schedule[run, e]
    dt = control[step, 0]
    lin = travel[run][0]
    ang = travel[run][1]
    if reset[run] == 0:
        lin = lin + wp.abs(control[step, 1] * dt)
        ang = ang + wp.abs(control[step, 2] * dt)
    go = int(0)
    if e == 0 or reset[run] != 0 or reloc_left[run] > 0:
        go = 1
    if linear_update <= 0.0 and angular_update <= 0.0:
        go = 1
    if linear_update > 0.0 and lin >= linear_update:
        go = 1
    if angular_update > 0.0 and ang >= angular_update:
        go = 1
    gap = unobserved[step]
    if (gap_linear > 0.0 and gap[0] > gap_linear) or (gap_angular > 0.0 and gap[1] > gap_angular):
        if e > 0 and reset[run] == 0 and reloc_left[run] == 0 and laser_on[run] != 0:
            search[run] = 1
            go = 1
    if go == 1:
        travel[run] = wp.vec2(0.0, 0.0)
    else:
        travel[run] = wp.vec2(lin, ang)
        laser_on[run] = 0
        mag_on[run] = 0
    process[run] = go


@wp.kernel(enable_backward=False)
def reloc_travel_kernel(entry: wp.array(dtype=wp.int32), active: wp.array(dtype=wp.int32),
                        reset: wp.array(dtype=wp.int32), reloc_left: wp.array(dtype=wp.int32),
                        schedule: wp.array2d(dtype=wp.int32), control: wp.array2d(dtype=wp.float32),
                        reloc_travel: wp.array(dtype=wp.vec2)):
    run = wp.tid()
    if active[run] == 0:
        return
    if reset[run] != 0:
        # the reappearance step's own control is the dropped gap's motion: the cloud does not move by it
        reloc_travel[run] = wp.vec2(0.0, 0.0)
        return
    if reloc_left[run] <= 0:
        return
    step = schedule[run, entry[0]]
    dt = control[step, 0]
    moved = reloc_travel[run]
    reloc_travel[run] = wp.vec2(moved[0] + wp.abs(control[step, 1] * dt), moved[1] + wp.abs(control[step, 2] * dt))


@wp.kernel(enable_backward=False)
def decide_kernel(active: wp.array(dtype=wp.int32), process: wp.array(dtype=wp.int32),
                  ess: wp.array(dtype=wp.float32),
                  spread: wp.array(dtype=wp.float32), particle_count: int, resample_ess_ratio: float,
                  reloc_resample_ess_ratio: float,
                  convergence_spread: float, convergence_left: int, min_travel: float, min_turn: float,
                  reloc_travel: wp.array(dtype=wp.vec2), n_active: wp.array(dtype=wp.int32),
                  reloc_left: wp.array(dtype=wp.int32), n_out: wp.array(dtype=wp.int32),
                  mapping: wp.array(dtype=wp.int32), resampling: wp.array(dtype=wp.int32),
                  relocalizing: wp.array(dtype=wp.int32)):
    run = wp.tid()
    if active[run] == 0 or process[run] == 0:
        mapping[run] = 0
        resampling[run] = 0
        relocalizing[run] = 0
        n_out[run] = n_active[run]
        return
    n = n_active[run]
    m = n
    left = reloc_left[run]
    ratio = resample_ess_ratio
    if left > 0:
        ratio = reloc_resample_ess_ratio
        relocalizing[run] = 1
        mapping[run] = 0
        left = left - 1
        if convergence_spread > 0.0 and spread[run] < convergence_spread and left <= convergence_left:
            far = int(1)
            if min_travel > 0.0 or min_turn > 0.0:
                moved = reloc_travel[run]
                far = 0
                if min_travel > 0.0 and moved[0] >= min_travel:
                    far = 1
                if min_turn > 0.0 and moved[1] >= min_turn:
                    far = 1
            if far == 1:
                left = 0
        if left == 0:
            m = particle_count
        reloc_left[run] = left
    else:
        relocalizing[run] = 0
        mapping[run] = 1
    n_out[run] = m
    r = int(0)
    if m != n or ratio >= 1.0 or ess[run] < ratio * float(n):
        r = 1
    resampling[run] = r


@wp.kernel(enable_backward=False)
def record_kernel(entry: wp.array(dtype=wp.int32), active: wp.array(dtype=wp.int32),
                  estimate: wp.array(dtype=wp.vec3), ess: wp.array(dtype=wp.float32),
                  spread: wp.array(dtype=wp.float32), relocalizing: wp.array(dtype=wp.int32),
                  trajectory: wp.array2d(dtype=wp.vec3), ess_log: wp.array2d(dtype=wp.float32),
                  spread_log: wp.array2d(dtype=wp.float32), reloc_log: wp.array2d(dtype=wp.int32)):
    run = wp.tid()
    if active[run] == 0:
        return
    e = entry[0]
    trajectory[run, e] = estimate[run]
    ess_log[run, e] = ess[run]
    spread_log[run, e] = spread[run]
    reloc_log[run, e] = relocalizing[run]


@wp.kernel(enable_backward=False)
def advance_kernel(entry: wp.array(dtype=wp.int32)):
    entry[0] = entry[0] + 1


def launch_begin_entry(entry, length, start, hijack, mode, active, reset, moving, laser_on, mag_on, *,
                       device) -> None:
    """Flags per run for the current entry: active (inside its schedule and past its fork point),
    reset (hijack before this entry; never at entry 0), moving (active and not reset) and the
    scored terms of its mode."""
    wp.launch(begin_entry_kernel, dim=length.shape[0], device=device,
              inputs=[entry, length, start, hijack, mode, active, reset, moving, laser_on, mag_on])


def launch_process_gate(entry, active, reset, reloc_left, schedule, control, travel, laser_on, mag_on, process,
                        unobserved, search, *, linear_update: float, angular_update: float, gap_linear: float = 0.0,
                        gap_angular: float = 0.0, device) -> None:
    """Which active runs process (weight, resample, map) the current entry's scan.

    The odometry travel since the last processed scan (``travel``: distance [m], |turn| [rad],
    (runs,) vec2, from ``|speed| dt`` and ``|turn rate| dt`` of each entry's control) is
    accumulated; a run processes its scan at entry 0, at a hijack, while relocalising, and once
    the travel reaches ``linear_update`` [m] or ``angular_update`` [rad] (GMapping's
    ``linearUpdate`` / ``angularUpdate``; both 0: every scan), which restarts the travel. A run
    that does not process has its ``laser_on`` and ``mag_on`` cleared: its particles only move.

    A step whose unobserved motion (``unobserved[step]``: distance [m], turn [rad], (steps,) vec2)
    exceeds ``gap_linear`` or ``gap_angular`` (0: never) sets ``search`` (runs,) and is processed,
    whatever the travel, when the run scores the laser, is past entry 0 and is not relocalising:
    its motion may be that far off, so the odometry gap search (:mod:`magslam_warp.kernels.gapsearch`)
    must look before the map is written again.
    """
    wp.launch(process_gate_kernel, dim=active.shape[0], device=device,
              inputs=[entry, active, reset, reloc_left, schedule, control, float(linear_update),
                      float(angular_update), travel, laser_on, mag_on, process, unobserved, float(gap_linear),
                      float(gap_angular), search])


def launch_reloc_travel(entry, active, reset, reloc_left, schedule, control, reloc_travel, *, device) -> None:
    """The odometry each run has driven [m] and turned [rad] since its hijack's reappearance.

    ``reloc_travel`` (runs,) vec2 is zeroed where a run is reset this entry (the reappearance's
    own control is the dropped gap's motion, which the reset cloud does not take) and grows by
    ``|speed| dt`` and ``|turn rate| dt`` of the entry's control at every later entry the run is
    relocalising (``reloc_left`` > 0, counted before this entry's decision); elsewhere it is left
    as it is. Launch after the hijack reset (which sets ``reloc_left``) and before
    :func:`launch_decide`, which reads it.
    """
    wp.launch(reloc_travel_kernel, dim=active.shape[0], device=device,
              inputs=[entry, active, reset, reloc_left, schedule, control, reloc_travel])


def launch_decide(active, process, ess, spread, n_active, reloc_left, n_out, mapping, resampling, relocalizing, *,
                  particle_count: int, resample_ess_ratio: float, convergence_spread: float,
                  convergence_left: int = 2**30, reloc_resample_ess_ratio: float | None = None,
                  reloc_travel=None, min_travel: float = 0.0, min_turn: float = 0.0, device) -> None:
    """After weighting: count down relocalisation, pick n_out, and decide mapping and resampling.

    A run that does not process this entry (``process`` 0, see :func:`launch_process_gate`)
    neither maps nor resamples, and keeps its particle count. A relocalising run does not map; on
    its last relocalisation entry, or when its spread falls below ``convergence_spread`` [m] (if
    > 0) once at most ``convergence_left`` entries are left and, where ``min_travel`` [m] or
    ``min_turn`` [rad] is > 0, it has driven at least ``min_travel`` or turned at least
    ``min_turn`` since the reappearance (``reloc_travel``, :func:`launch_reloc_travel`), it
    resamples down to ``particle_count``. A run
    resamples when its count changes, when the ratio is >= 1 (every entry, the paper) or when
    ESS < ratio * n; the ratio is ``reloc_resample_ess_ratio`` on relocalisation entries (None: the
    same ``resample_ess_ratio``).

    Raises:
        ValueError: ``min_travel`` or ``min_turn`` > 0 without ``reloc_travel``.
    """
    reloc_ratio = resample_ess_ratio if reloc_resample_ess_ratio is None else reloc_resample_ess_ratio
    if reloc_travel is None:
        if min_travel > 0 or min_turn > 0:
            raise ValueError("launch_decide: a travel minimum needs reloc_travel")
        reloc_travel = wp.zeros(1, dtype=wp.vec2, device=device)
    wp.launch(decide_kernel, dim=active.shape[0], device=device,
              inputs=[active, process, ess, spread, int(particle_count), float(resample_ess_ratio),
                      float(reloc_ratio), float(convergence_spread),
                      int(convergence_left), float(min_travel), float(min_turn), reloc_travel, n_active, reloc_left,
                      n_out, mapping, resampling, relocalizing])


def launch_record(entry, active, estimate, ess, spread, relocalizing, trajectory, ess_log, spread_log, reloc_log, *,
                  device) -> None:
    """Store this entry's estimate, ESS, spread and relocalising flag in the (runs, entries) logs."""
    wp.launch(record_kernel, dim=active.shape[0], device=device,
              inputs=[entry, active, estimate, ess, spread, relocalizing, trajectory, ess_log, spread_log, reloc_log])


def launch_advance(entry, *, device) -> None:
    """Increment the device entry counter."""
    wp.launch(advance_kernel, dim=1, device=device, inputs=[entry])
