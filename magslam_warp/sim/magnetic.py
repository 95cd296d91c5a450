"""Indoor magnetic field: the earth's field plus the anomalies of building steel [uT].

The field is static (a building does not move), so two passes at the same place read the same
values up to sensor noise; it is a sum of

* the earth's field: horizontal ``EARTH_HORIZONTAL_UT`` toward magnetic north, which lies
  ``DECLINATION_DEG`` from world +y (geographic north), and ``EARTH_VERTICAL_UT`` downward;
* steel columns on a regular structural grid (6 m), each a vertical bar magnetised by the earth's
  vertical field (two magnetic poles, at its foot and its head) plus a remanent horizontal dipole
  of random strength and direction, so the columns do not repeat with any period;
* ceiling beams: weak dipoles 3.2 m up across the corridors every 6 m;
* floor steel (rebar, ducts): dipoles 0.4 m below the floor at random places along the routes
  (mean spacing 0.8 m), random moments; they make the planar magnitude vary by tens of percent
  over 1-3 m, like the paper's Fig. 2;
* equipment: strong dipoles at random places 1.6-4 m off the routes (rooms behind the walls).

Everything random is drawn from the seed's generator. Moments are expressed as mu0/(4 pi) * m
[uT m^3] and pole strengths as mu0/(4 pi) * q [uT m^2], so no physical constants appear.
World frame: x, y horizontal, z up; the sensor is ``SENSOR_HEIGHT`` above the floor.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from magslam_warp.sim.worlds import HALLWAY_HALF_WIDTH, World

EARTH_HORIZONTAL_UT = 20.0
"""Horizontal component of the earth's field [uT]."""
EARTH_VERTICAL_UT = 45.0
"""Downward vertical component of the earth's field [uT] (northern mid-latitudes)."""
DECLINATION_DEG = -14.5
"""Magnetic declination [deg], east positive (-14.5: magnetic north lies west of world +y)."""
SENSOR_HEIGHT = 0.3
"""Height of the magnetometer above the floor [m]."""
MAGNETIC_NORTH_AZIMUTH = np.pi / 2 - np.radians(DECLINATION_DEG)
"""World-frame angle [rad] (counter-clockwise from +x) of the earth's horizontal field."""

_MIN_DISTANCE = 0.25  # [m] keeps the point-source fields finite for points next to a source


@dataclass(frozen=True)
class MagneticField:
    """A static field: a uniform background plus point dipoles and magnetic poles.

    Attributes:
        background: Uniform (earth's) field (Bx, By, Bz) [uT], shape (3,).
        dipole_positions: Dipole positions (x, y, z) [m], shape (M, 3).
        dipole_moments: mu0/(4 pi) * moment [uT m^3], shape (M, 3).
        pole_positions: Pole positions (x, y, z) [m], shape (P, 3).
        pole_strengths: mu0/(4 pi) * pole strength [uT m^2], shape (P,).
    """

    background: np.ndarray
    dipole_positions: np.ndarray
    dipole_moments: np.ndarray
    pole_positions: np.ndarray
    pole_strengths: np.ndarray

    def at(self, points: np.ndarray, chunk: int = 1024) -> np.ndarray:
        """World-frame field (Bx, By, Bz) [uT] at ``points`` (x, y, z) [m], shape (N, 3) -> (N, 3)."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        out = np.empty_like(points)
        for start in range(0, len(points), chunk):
            p = points[start:start + chunk]
            out[start:start + chunk] = self.background + _dipoles(p, self.dipole_positions, self.dipole_moments) \
                + _poles(p, self.pole_positions, self.pole_strengths)
        return out

    def planar_at(self, xy: np.ndarray, z: float = SENSOR_HEIGHT) -> np.ndarray:
        """Planar magnitude sqrt(Bx^2 + By^2) [uT] at positions (x, y) [m], height ``z``."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        b = self.at(np.column_stack([xy, np.full(len(xy), z)]))
        return np.hypot(b[:, 0], b[:, 1])


def _dipoles(p: np.ndarray, pos: np.ndarray, moment: np.ndarray) -> np.ndarray:
    if len(pos) == 0:
        return np.zeros_like(p)
    r = p[:, None, :] - pos[None, :, :]
    dist = np.maximum(np.linalg.norm(r, axis=2, keepdims=True), _MIN_DISTANCE)
    rhat = r / dist
    mdotr = np.sum(moment[None] * rhat, axis=2, keepdims=True)
    return np.sum((3.0 * mdotr * rhat - moment[None]) / dist ** 3, axis=1)


def _poles(p: np.ndarray, pos: np.ndarray, strength: np.ndarray) -> np.ndarray:
    if len(pos) == 0:
        return np.zeros_like(p)
    r = p[:, None, :] - pos[None, :, :]
    dist = np.maximum(np.linalg.norm(r, axis=2, keepdims=True), _MIN_DISTANCE)
    return np.sum(strength[None, :, None] * r / dist ** 3, axis=1)


def earth_field() -> np.ndarray:
    """The earth's field (Bx, By, Bz) [uT] in the world frame."""
    a = MAGNETIC_NORTH_AZIMUTH
    return np.array([EARTH_HORIZONTAL_UT * np.cos(a), EARTH_HORIZONTAL_UT * np.sin(a), -EARTH_VERTICAL_UT])


def _random_directions(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _route_samples(world: World, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Points every ``spacing`` m along all routes and the unit normals (left) there."""
    pts, normals = [], []
    for route in world.routes:
        w = route.waypoints
        for a, b in zip(w[:-1], w[1:]):
            d = b - a
            n = max(int(np.ceil(np.hypot(*d) / spacing)), 1)
            t = (np.arange(n) + 0.5) / n
            pts.append(a + t[:, None] * d)
            u = d / np.hypot(*d)
            normals.append(np.tile([-u[1], u[0]], (n, 1)))
    return np.concatenate(pts), np.concatenate(normals)


def _column_sites(world: World, rng: np.random.Generator, spacing: float = 6.0) -> np.ndarray:
    xmin, ymin, xmax, ymax = world.bounds
    xs = np.arange(xmin + rng.uniform(0.5, spacing), xmax, spacing)
    if world.corridor is not None:
        ys = np.array([-HALLWAY_HALF_WIDTH - 0.2, HALLWAY_HALF_WIDTH + 0.2]) + world.corridor[2]
    else:
        ys = np.arange(ymin, ymax + 1e-9, spacing)
    return np.array([(x, y) for x in xs for y in ys], dtype=np.float64).reshape(-1, 2)


def _far_from_routes(xy: np.ndarray, route_pts: np.ndarray, min_distance: float) -> np.ndarray:
    d = np.min(np.linalg.norm(xy[:, None, :] - route_pts[None, :, :], axis=2), axis=1)
    return d >= min_distance


def building_field(world: World, rng: np.random.Generator) -> MagneticField:
    """Place the building's steel for ``world`` with ``rng`` and return the resulting field."""
    dip_pos, dip_mom, pole_pos, pole_q = [], [], [], []

    # Columns: induced poles at foot (z = -1 m) and head (z = 3.5 m) plus a remanent dipole.
    cols = _column_sites(world, rng)
    n = len(cols)
    q = rng.lognormal(np.log(12.0), 0.5, n)
    pole_pos += [np.column_stack([cols, np.full(n, -1.0)]), np.column_stack([cols, np.full(n, 3.5)])]
    pole_q += [q, -q]
    dip_pos.append(np.column_stack([cols, rng.uniform(0.2, 1.5, n)]))
    horiz = rng.uniform(0, 2 * np.pi, n)
    dip_mom.append(rng.lognormal(np.log(4.0), 0.6, n)[:, None]
                   * np.column_stack([np.cos(horiz), np.sin(horiz), rng.uniform(-0.3, 0.3, n)]))

    # Ceiling beams across the routes every 6 m.
    beams, normals = _route_samples(world, 6.0)
    dip_pos.append(np.column_stack([beams, np.full(len(beams), 3.2)]))
    dip_mom.append(rng.lognormal(np.log(6.0), 0.5, len(beams))[:, None] * _random_directions(rng, len(beams)))

    # Floor steel: random places along the routes, a little to either side.
    dense, normals = _route_samples(world, 0.05)
    count = rng.poisson(len(dense) * 0.05 / 0.7)
    pick = rng.integers(0, len(dense), count)
    xy = dense[pick] + normals[pick] * rng.normal(0.0, 0.6, count)[:, None] \
        + rng.uniform(-0.025, 0.025, (count, 2))
    dip_pos.append(np.column_stack([xy, np.full(count, -0.4)]))
    dip_mom.append(rng.lognormal(np.log(0.9), 0.6, count)[:, None] * _random_directions(rng, count))

    # Equipment: strong dipoles 1.6-4 m off the routes.
    count = max(int(len(dense) * 0.05 / 4.0), 1)
    pick = rng.integers(0, len(dense), count * 3)
    side = rng.choice([-1.0, 1.0], count * 3)
    xy = dense[pick] + normals[pick] * (side * rng.uniform(1.6, 4.0, count * 3))[:, None]
    xy = xy[_far_from_routes(xy, dense, 1.5)][:count]
    dip_pos.append(np.column_stack([xy, rng.uniform(0.3, 1.2, len(xy))]))
    dip_mom.append(rng.lognormal(np.log(10.0), 0.6, len(xy))[:, None] * _random_directions(rng, len(xy)))

    return MagneticField(
        background=earth_field(),
        dipole_positions=np.concatenate(dip_pos), dipole_moments=np.concatenate(dip_mom),
        pole_positions=np.concatenate(pole_pos), pole_strengths=np.concatenate(pole_q),
    )


def body_frame(field_world: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Rotate world-frame fields (N, 3) into body frames with headings ``yaw`` [rad], shape (N,).

    Body frame: x forward, y left, z up. Bx and By depend on the heading; sqrt(Bx^2 + By^2)
    and Bz do not.
    """
    c, s = np.cos(yaw), np.sin(yaw)
    bx, by, bz = field_world[:, 0], field_world[:, 1], field_world[:, 2]
    return np.column_stack([c * bx + s * by, -s * bx + c * by, bz])


def compass_heading(field_body: np.ndarray) -> np.ndarray:
    """Compass heading [rad] from body-frame fields: atan2(By, Bx), in (-pi, pi].

    This is the magnetic heading measured clockwise from magnetic north (0: facing magnetic
    north, +pi/2: facing magnetic east), as a real compass reads it, so anomalies distort it.
    In the undisturbed earth's field it equals ``MAGNETIC_NORTH_AZIMUTH - yaw`` (wrapped), i.e.
    ``yaw = MAGNETIC_NORTH_AZIMUTH - compass``.
    """
    return np.arctan2(field_body[:, 1], field_body[:, 0])
