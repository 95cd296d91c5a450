"""The simulator: drive a world's routes and record laser, odometry and magnetometer per step.

Randomness comes only from ``np.random.SeedSequence(seed)``, split into independent streams
for the world (segment-2 start), the building's steel, the driving and the sensors, so a
recording is identical for the same (world, seed, options) and, for example, a different noise
level leaves the magnetic field and the path unchanged.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass

import numpy as np

from magslam_warp.errors import MagslamError
from magslam_warp.recording import Recording
from magslam_warp.sim import sensors
from magslam_warp.sim.magnetic import (DECLINATION_DEG, EARTH_HORIZONTAL_UT, EARTH_VERTICAL_UT,
                                       MagneticField, building_field)
from magslam_warp.sim.trajectory import LOOKAHEAD, drive
from magslam_warp.sim.worlds import World, build_world


MIN_DT = 1e-3
"""Shortest nominal time between scans [s] (1 kHz, beyond any laser scanner)."""
MAX_LENGTH = 2000.0
"""Longest corridor [m]."""
MAX_STEPS = 1_000_000
"""Most scans of one simulated recording (its ranges alone are 724 MB at 181 beams)."""


@dataclass(frozen=True)
class SimConfig:
    """Options of :func:`simulate` (all keyword options; None means the world's default).

    Attributes:
        speed: Cruise speed [m/s] (default 0.3).
        dt: Nominal time between scans [s] (default 0.08).
        dt_jitter: Relative uniform jitter of dt (default 0.05).
        length: Corridor length [m] of ``hallway`` (default 40) / ``hallway-elevator`` (45).
        return_trip: ``hallway``: drive back along the other side (default True).
        furniture: ``hallway``: doors and furniture every 5 m (default True); False: bare walls.
        start_x: ``hallway-elevator``: x [m] where segment 2 starts (default: from the seed, 8-14).
        laps: ``office-loop``: times the loop is driven (default 1).
        max_range: Practical laser range [m]; farther returns read no-return (default 20).
        range_noise: Laser noise standard deviation [m] (default 0.01).
        dropout_rate: Probability per beam of a spurious no-return (default 0.005).
        range_resolution: Laser range quantum [m] (default 0.01; 0 = none).
        mag_noise: Magnetometer noise per axis [uT] (default 0.3).
        speed_noise: Relative per-step noise of the logged speed (default 0.03).
        speed_bias: Std of the per-recording relative speed scale error (default 0.02).
        turn_noise: Per-step noise of the logged turn rate [rad/s] (default 0.01).
        turn_scale: Std of the per-recording relative turn-rate scale error (default 0.03).
        turn_bias: Std of the per-recording turn-rate offset [rad/s] (default 0.002).
    """

    speed: float = 0.3
    dt: float = 0.08
    dt_jitter: float = 0.05
    length: float | None = None
    return_trip: bool | None = None
    furniture: bool | None = None
    start_x: float | None = None
    laps: float | None = None
    max_range: float = 20.0
    range_noise: float = 0.01
    dropout_rate: float = 0.005
    range_resolution: float = 0.01
    mag_noise: float = 0.3
    speed_noise: float = 0.03
    speed_bias: float = 0.02
    turn_noise: float = 0.01
    turn_scale: float = 0.03
    turn_bias: float = 0.002

    def __post_init__(self) -> None:
        positive = ("speed", "dt", "max_range")
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise MagslamError(f"simulate: option {name} must be a positive number, got {value!r}")
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name in positive or value is None or isinstance(value, bool):
                continue
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value >= 0):
                raise MagslamError(f"simulate: option {f.name} must be a number >= 0, got {value!r}")
        if self.dt_jitter >= 1 or self.dropout_rate > 1:
            raise MagslamError("simulate: dt_jitter must be < 1 and dropout_rate <= 1")
        if self.dt < MIN_DT:
            raise MagslamError(f"simulate: option dt must be >= {MIN_DT:g} s, got {self.dt!r}")
        step = self.speed * self.dt * (1 + self.dt_jitter)
        if not step <= LOOKAHEAD:
            raise MagslamError(f"simulate: speed x dt must keep a step within the {LOOKAHEAD:g} m the robot steers "
                               f"ahead, got {self.speed:g} m/s x {self.dt:g} s (x {1 + self.dt_jitter:g} jitter) "
                               f"= {step:.3g} m")
        if self.length is not None and self.length > MAX_LENGTH:
            raise MagslamError(f"simulate: option length must be <= {MAX_LENGTH:g} m, got {self.length!r}")
        if self.max_range >= sensors.NO_RETURN:
            raise MagslamError(f"simulate: max_range must be < {sensors.NO_RETURN} m (the no-return value)")

    @classmethod
    def from_options(cls, **options) -> "SimConfig":
        """Build from keyword options; an unknown name is a :class:`MagslamError`."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(options) - known)
        if unknown:
            raise MagslamError(f"simulate: unknown option(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
        return cls(**options)

    def world_options(self) -> dict:
        return {"length": self.length, "return_trip": self.return_trip, "furniture": self.furniture,
                "start_x": self.start_x, "laps": self.laps}


@dataclass(frozen=True)
class Simulation:
    """A simulated recording together with the truth behind it.

    Attributes:
        recording: What the robot logged (poses are the ground truth).
        true_control: Noise-free controls (dt [s], speed [m/s], turn rate [rad/s]), shape (T, 3).
        segment_starts: True pose (x, y, yaw) before the first step of each segment, shape (K, 3).
        world: The floor plan.
        field: The magnetic field.
    """

    recording: Recording
    true_control: np.ndarray
    segment_starts: np.ndarray
    world: World
    field: MagneticField


def _streams(seed: int) -> list[np.random.Generator]:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise MagslamError(f"simulate: seed must be an integer >= 0, got {seed!r}")
    return [np.random.default_rng(s) for s in np.random.SeedSequence(int(seed)).spawn(4)]


def make_world(world: str, seed: int, **world_options) -> World:
    """The floor plan and routes of ``world`` for ``seed`` (world options: length, return_trip, furniture,
    start_x, laps)."""
    rng = _streams(seed)[0]
    try:
        return build_world(world, rng, **world_options)
    except TypeError as exc:
        raise MagslamError(f"simulate {world}: {exc}") from None


def run_simulation(world: str, seed: int, **options) -> Simulation:
    """Simulate ``world`` with ``seed``; ``options`` are :class:`SimConfig` fields."""
    config = SimConfig.from_options(**options)
    world_rng, field_rng, drive_rng, sensor_rng = _streams(seed)
    try:
        plan = build_world(world, world_rng, **config.world_options())
    except TypeError as exc:
        raise MagslamError(f"simulate {world}: {exc}") from None
    route_m = sum(float(np.hypot(*np.diff(np.asarray(r.waypoints, float), axis=0).T).sum()) for r in plan.routes)
    expected = route_m / (config.speed * config.dt)
    if expected > MAX_STEPS:
        raise MagslamError(f"simulate {world}: {route_m:.0f} m of route at {config.speed:g} m/s every {config.dt:g} s "
                           f"is about {expected:.3g} scans, over the limit of {MAX_STEPS}; raise speed or dt")
    field = building_field(plan, field_rng)

    starts, controls, poses, hijack = [], [], [], []
    for k, route in enumerate(plan.routes):
        start, control, pose = drive(route, drive_rng, speed=config.speed, dt=config.dt,
                                     dt_jitter=config.dt_jitter)
        starts.append(start)
        controls.append(control)
        poses.append(pose)
        flags = np.zeros(len(control), bool)
        flags[0] = k > 0
        hijack.append(flags)
    true_control = np.concatenate(controls)
    pose = np.concatenate(poses)

    ranges = sensors.laser_scans(pose, plan.segments, sensor_rng, max_range=config.max_range,
                                 noise=config.range_noise, dropout_rate=config.dropout_rate,
                                 resolution=config.range_resolution)
    mag, compass = sensors.magnetometer(field, pose, sensor_rng, noise=config.mag_noise)
    logged = sensors.odometry(true_control, sensor_rng, speed_noise=config.speed_noise,
                              speed_bias=config.speed_bias, turn_noise=config.turn_noise,
                              turn_scale=config.turn_scale, turn_bias=config.turn_bias)
    dt32 = true_control[:, 0].astype(np.float32)
    recording = Recording(
        time=np.cumsum(dt32.astype(np.float64)),     # exact: dt lies on the DT_QUANTUM grid
        ranges=ranges, beam_angles=sensors.BEAM_ANGLES,
        range_min=sensors.RANGE_MIN, range_max=config.max_range, no_return=sensors.NO_RETURN,
        control=np.column_stack([dt32, logged[:, 1:].astype(np.float32)]),
        compass=compass, mag=mag, hijack=np.concatenate(hijack),
        pose=pose, pose_kind="ground_truth",
        metadata=_metadata(plan, seed, config),
    )
    return Simulation(recording=recording, true_control=true_control, segment_starts=np.asarray(starts),
                      world=plan, field=field)


def simulate(world: str, seed: int, **options) -> Recording:
    """Simulate a recording of ``world`` (a name in :data:`WORLDS`), deterministic per ``seed``.

    Args:
        world: ``"hallway"``, ``"hallway-elevator"`` or ``"office-loop"``.
        seed: Integer >= 0; the same (world, seed, options) give identical arrays.
        **options: :class:`SimConfig` fields, e.g. ``speed=0.3``, ``dt=0.08``, ``length=45``.

    Returns:
        The recording with ground-truth poses (``pose_kind="ground_truth"``), magnetometer in uT.
    """
    return run_simulation(world, seed, **options).recording


def _metadata(plan: World, seed: int, config: SimConfig) -> dict[str, str]:
    options = {k: v for k, v in dataclasses.asdict(config).items() if v is not None}
    return {
        "source": "magslam-warp simulate",
        "world": plan.name,
        "seed": str(int(seed)),
        "description": plan.description,
        "sensor": (f"simulated SICK LMS200: {sensors.BEAM_COUNT} beams over 180 deg, practical max range "
                   f"{config.max_range:g} m (no-return {sensors.NO_RETURN} m), noise {config.range_noise:g} m; "
                   f"3-axis magnetometer {config.mag_noise:g} uT noise at 0.3 m; wheel odometry"),
        "mag_unit": "uT",
        "mag_frame": "body: x forward, y left, z up",
        "compass": "atan2(By, Bx) of the body-frame field [rad]: heading clockwise from magnetic north, "
                   "distorted by anomalies",
        "earth_field": (f"horizontal {EARTH_HORIZONTAL_UT:g} uT, vertical {EARTH_VERTICAL_UT:g} uT down, "
                        f"declination {DECLINATION_DEG:g} deg from world +y"),
        "options": json.dumps(options, sort_keys=True),
    }
