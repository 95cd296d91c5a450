"""Localization on a saved map (map fixed, no mapping): the ``localize`` application.

The maps come from files: an occupancy map in the ROS ``map_server`` form (PGM + YAML, what
``magslam-warp run`` writes, see :mod:`magslam_warp.writers.rosmap`) and/or a magnetic map
(:mod:`magslam_warp.io.magmap`). They are loaded unchanged into every run of one engine batch
(:mod:`magslam_warp.engine.fixed_map`); the filter weights its particles with ``mode`` (``mag``,
``laser`` or ``laser+mag``) and never updates the maps. Runs start at a given pose (tracking) or,
without one, with the uniform reset over the mapped free cells (global localization, the paper's
hijack recovery) and ``reloc_iterations`` of relocalization.

The filter's cell sizes follow the maps: ``cell_size`` becomes the occupancy map's resolution,
``mag_cell_size`` the magnetic map's cell rounded to a whole number of occupancy cells (the
magnetic map is resampled onto it by nearest cell centre). The reference poses of a recording
are compared with the estimate directly, without alignment, so they must be in the map frame
(true for maps built from the same reference, e.g. the magnetic CSV data).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from magslam_warp.engine import FilterConfig, RunSpec
from magslam_warp.devices import resolve_device
from magslam_warp.engine.engine import Engine
from magslam_warp.engine.fixed_map import FixedMaps, fixed_maps
from magslam_warp.errors import MagslamError
from magslam_warp.modes import missing_sensor
from magslam_warp.io.magmap import MagneticMap, read_magnetic_map
from magslam_warp.writers.rosmap import read_ros_map
from magslam_warp.recording import Recording


def maps_config(config: FilterConfig, *, resolution: float | None, mag_cell: float | None) -> FilterConfig:
    """``config`` with its cell sizes set from the maps (see the module doc)."""
    cell = float(resolution) if resolution is not None else float(config.cell_size)
    if mag_cell is None:
        mag = max(float(config.mag_cell_size), cell)
    else:
        mag = float(mag_cell)
        if resolution is None:                      # magnetic map only: occupancy cells divide it
            cell = mag / max(1, math.ceil(mag / float(config.cell_size) - 1e-9))
    mag = cell * max(1, round(mag / cell))
    return config.replace(cell_size=cell, mag_cell_size=mag)


def load_maps(config: FilterConfig, *, occupancy_yaml: str | os.PathLike | None = None,
              mag_map: str | os.PathLike | MagneticMap | None = None,
              start=None) -> tuple[FixedMaps, FilterConfig]:
    """Read the map files and build the fixed maps and the configuration they need.

    Raises:
        MagslamError: neither map, or a map file that is not one (one line naming it).
    """
    if occupancy_yaml is None and mag_map is None:
        raise MagslamError("localize: give --map (occupancy PGM + YAML), --mag-map (.npz) or both")
    occ = resolution = origin = None
    if occupancy_yaml is not None:
        occ, resolution, pose = read_ros_map(occupancy_yaml)
        if abs(pose[2]) > 1e-9:
            raise MagslamError(f"{occupancy_yaml}: a rotated map origin (yaw {pose[2]}) is not supported")
        origin = (pose[0], pose[1])
    mm = read_magnetic_map(mag_map) if isinstance(mag_map, (str, os.PathLike)) else mag_map
    cfg = maps_config(config, resolution=resolution, mag_cell=None if mm is None else mm.cell_size)
    maps = fixed_maps(cfg, occupancy=occ, resolution=resolution, origin=origin,
                      mag_mean=None if mm is None else mm.mean,
                      mag_origin=None if mm is None else (mm.origin_x, mm.origin_y),
                      mag_cell_size=None if mm is None else mm.cell_size, start=start)
    return maps, cfg


@dataclass
class Localization:
    """The runs of one localization batch.

    Attributes:
        trajectories: Estimated poses in the map frame per run, (runs, T, 3).
        steps: Recording step per entry per run, (runs, T).
        spread: Particle spread per entry [m], (runs, T).
        relocalizing: Entries still relocalizing, (runs, T) bool.
        position_error_m: Distance to the reference pose per entry, (runs, T), NaN without one.
    """

    trajectories: np.ndarray
    steps: np.ndarray
    spread: np.ndarray
    relocalizing: np.ndarray
    position_error_m: np.ndarray


def localize(recording: Recording, maps: FixedMaps, config: FilterConfig, *, seeds, mode: str = "laser+mag",
             schedules: list[np.ndarray] | None = None, device: str = "cpu", progress=None) -> Localization:
    """Run one localization per seed on ``maps`` (one engine batch) and measure it.

    Args:
        recording: The recording (laser optional for ``mode="mag"``).
        maps: The fixed maps (:func:`load_maps`).
        config: Filter configuration (cell sizes as :func:`load_maps` returns them).
        seeds: One run per seed.
        mode: ``"mag"``, ``"laser"`` or ``"laser+mag"``.
        schedules: Recording steps per run (same length each); None: every step.
        device: Warp device.
        progress: ``progress(done, total)`` in entries.

    Raises:
        MagslamError: a laser mode on a recording without laser, or bad runs.
    """
    missing = missing_sensor(mode, has_laser=recording.has_laser, has_mag=recording.has_mag)
    if missing is not None:
        hint = " (use --mode mag)" if missing == "laser scans" and recording.has_mag else ""
        raise MagslamError(f"localize: mode {mode!r} needs {missing}; this recording has none{hint}")
    seeds = [int(s) for s in seeds]
    if schedules is None:
        schedules = [None] * len(seeds)
    specs = [RunSpec(seed=s, mode=mode, schedule=sch, hijack=None if sch is None else np.zeros(len(sch), bool))
             for s, sch in zip(seeds, schedules)]
    engine = Engine(recording, config, specs, device=resolve_device(device), fixed_maps=maps,
                    snapshot_iterations=())
    results = engine.run(progress)
    traj = np.stack([r.trajectory for r in results])
    steps = np.stack([r.steps for r in results])
    if recording.pose is not None:
        ref = recording.pose.astype(np.float64)[steps]
        err = np.hypot(traj[..., 0] - ref[..., 0], traj[..., 1] - ref[..., 1])
    else:
        err = np.full(traj.shape[:2], np.nan)
    return Localization(traj, steps, np.stack([r.spread for r in results]),
                        np.stack([r.relocalizing for r in results]), err)

