"""Simulated worlds: floor plans as line segments, solid boxes and the routes the robot drives.

A world is built from walls (horizontal or vertical polylines with door recesses cut into them),
side rooms and furniture boxes. Every obstacle ends up as line segments ``(x0, y0, x1, y1)`` [m]
for the laser; boxes are also kept as solid rectangles for the ground-truth occupancy grid.

The geometry of the hallways repeats exactly with ``World.period`` (doors, trash cans, benches,
cabinets), so laser scans one period apart look alike (the paper's Fig. 5); only the magnetic
sources (see :mod:`magslam_warp.sim.magnetic`) and the far ends break the symmetry. Geometry does
not depend on the seed; the seed picks the magnetic sources and, for ``hallway-elevator``, the
place where segment 2 starts.

World frame: x along the main corridor, y to its left, z up, origin at the corridor's left end
on its centre line (``office-loop``: the outer corner of the loop).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from magslam_warp.errors import MagslamError

HALLWAY_HALF_WIDTH = 1.25
"""Half the width of the simulated hallways [m] (a 2.5 m corridor)."""

HALLWAY_PERIOD = 5.0
"""Spacing [m] at which doors and furniture repeat along the hallways."""


@dataclass(frozen=True)
class Route:
    """One driven segment: a polyline the robot follows, with rounded corners.

    Attributes:
        waypoints: Corner points (x [m], y [m]), shape (n, 2); the robot starts on the first,
            heading to the second, and stops at the last.
        corner_radius: Radius [m] of the arcs that round the corners.
    """

    waypoints: np.ndarray
    corner_radius: float = 0.6


@dataclass(frozen=True)
class World:
    """A floor plan plus the routes driven through it.

    Attributes:
        name: World name (a key of :data:`magslam_warp.sim.WORLDS`).
        segments: Obstacle boundaries (x0, y0, x1, y1) [m], shape (S, 4), float64.
        boxes: Solid obstacles (xmin, ymin, xmax, ymax) [m], shape (K, 4); their edges are also
            in ``segments``.
        bounds: (xmin, ymin, xmax, ymax) [m] of everything in the world.
        routes: The driven segments in order; a hijack separates consecutive routes.
        period: Repeat spacing [m] of the furniture along the main corridor, or None.
        corridor: (xmin, xmax, y_centre) [m] of the main repeated corridor (None for loops).
        lobby: (xmin, ymin, xmax, ymax) [m] of the elevator lobby (hallway-elevator only).
        description: One line for the recording's metadata.
    """

    name: str
    segments: np.ndarray
    boxes: np.ndarray
    bounds: tuple[float, float, float, float]
    routes: tuple[Route, ...]
    period: float | None = None
    corridor: tuple[float, float, float] | None = None
    lobby: tuple[float, float, float, float] | None = None
    description: str = ""


@dataclass
class _Plan:
    """Mutable collector used while a world is being drawn."""

    segments: list = field(default_factory=list)
    boxes: list = field(default_factory=list)

    def polyline(self, points) -> None:
        for (x0, y0), (x1, y1) in zip(points[:-1], points[1:]):
            if (x0, y0) != (x1, y1):
                self.segments.append((x0, y0, x1, y1))

    def box(self, x0: float, y0: float, x1: float, y1: float) -> None:
        self.boxes.append((min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1)))
        self.polyline([(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)])

    def hwall(self, y: float, x0: float, x1: float, recesses=(), side: float = 1.0) -> None:
        """Wall along y from x0 to x1; each recess (a, b, depth) is cut ``depth`` toward ``side``.

        A recess with depth None is an opening (a gap in the wall).
        """
        pts = [(x0, y)]
        for a, b, depth in sorted(recesses):
            if depth is None:
                pts.append((a, y))
                self.polyline(pts)
                pts = [(b, y)]
            else:
                d = y + side * depth
                pts += [(a, y), (a, d), (b, d), (b, y)]
        pts.append((x1, y))
        self.polyline(pts)

    def vwall(self, x: float, y0: float, y1: float, recesses=(), side: float = 1.0) -> None:
        """Wall along x from y0 to y1; recesses (a, b, depth) go ``depth`` toward ``side`` in x."""
        tmp = _Plan()
        tmp.hwall(x, y0, y1, recesses, side)
        self.segments += [(yy0, xx0, yy1, xx1) for (xx0, yy0, xx1, yy1) in tmp.segments]

    def world(self, name: str, routes, **extra) -> World:
        seg = np.asarray(self.segments, dtype=np.float64).reshape(-1, 4)
        boxes = np.asarray(self.boxes, dtype=np.float64).reshape(-1, 4)
        xs, ys = seg[:, [0, 2]], seg[:, [1, 3]]
        bounds = (float(xs.min()), float(ys.min()), float(xs.max()), float(ys.max()))
        return World(name=name, segments=seg, boxes=boxes, bounds=bounds, routes=tuple(routes), **extra)


def _hallway_plan(length: float, lobby: tuple[float, float] | None, furniture: bool = True) -> _Plan:
    """A closed corridor along x in [0, length], y in [-h, h], furniture repeating every period.

    Per period (offset ``base``): a door recess in each wall, a trash can and a cabinet against
    the left (y > 0) wall, a bench against the right wall. ``lobby`` = (opening_x0, opening_x1)
    replaces the left wall there by the opening into a 5 m x 5 m elevator lobby. ``furniture``
    False leaves two bare parallel walls and the end walls (no recess, no box).
    """
    h, period = HALLWAY_HALF_WIDTH, HALLWAY_PERIOD
    plan = _Plan()
    top, bottom = [], []
    lobby_room = None
    if lobby is not None:
        a, b = lobby
        top.append((a, b, None))
        lobby_room = (a - 1.0, h, b + 1.0, h + 5.0)
    for k in range(int(np.floor((length - 0.5) / period)) if furniture else 0):
        base = k * period
        clear = lobby_room is None or base + period < lobby_room[0] - 0.2 or base > lobby_room[2] + 0.2
        if clear:
            top.append((base + 1.2, base + 2.2, 0.3))
            plan.box(base + 0.4, h - 0.45, base + 0.8, h - 0.05)        # trash can
            plan.box(base + 3.0, h - 0.5, base + 3.9, h)                # cabinet
        bottom.append((base + 3.2, base + 4.2, 0.3))
        plan.box(base + 0.9, -h + 0.05, base + 2.4, -h + 0.5)           # bench
    plan.hwall(h, 0.0, length, top, side=+1.0)
    plan.hwall(-h, 0.0, length, bottom, side=-1.0)
    plan.vwall(0.0, -h, h)
    plan.vwall(length, -h, h)
    if lobby_room is not None:
        x0, y0, x1, y1 = lobby_room
        plan.polyline([(x0, y0), (x0, y1)])
        plan.polyline([(x1, y0), (x1, y1)])
        plan.hwall(y1, x0, x1, [(x0 + 0.8, x0 + 2.0, 0.25), (x1 - 2.0, x1 - 0.8, 0.25)], side=+1.0)
        plan.box(x0 + 0.1, y0 + 0.1, x0 + 0.7, y0 + 0.7)               # planter
        plan.box(x1 - 0.6, y0 + 1.5, x1 - 0.1, y0 + 3.3)               # bench along the side wall
    return plan


def hallway(rng: np.random.Generator, *, length: float | None = None, return_trip: bool = True,
            furniture: bool = True) -> World:
    """The repetitive corridor driven end to end (and back on the other side when ``return_trip``).

    ``furniture`` False: two bare walls and the end walls, nothing else, so that away from the
    ends (beyond the laser's range) a scan pins the position across the corridor and the heading
    but says nothing along it: only the odometry does (the scan matcher's degenerate case).
    """
    length = 40.0 if length is None else float(length)
    if length < 12.0:
        raise MagslamError(f"simulate hallway: length must be >= 12 m, got {length}")
    plan = _hallway_plan(length, None, furniture)
    lane = 0.5 if return_trip else 0.0
    points = [(1.0, -lane), (length - 1.5, -lane)]
    if return_trip:
        points += [(length - 1.0, 0.0), (length - 1.5, lane), (1.0, lane)]
    route = Route(np.asarray(points, dtype=np.float64), corner_radius=0.5)
    described = f"furniture every {HALLWAY_PERIOD:g} m" if furniture else "bare walls"
    return plan.world("hallway", [route], period=HALLWAY_PERIOD if furniture else None, corridor=(0.0, length, 0.0),
                      description=f"straight {length:g} m x 2.5 m corridor, {described}")


def hallway_elevator(rng: np.random.Generator, *, length: float | None = None,
                     start_x: float | None = None) -> World:
    """Fig. 4 of the paper: segment 1 drives the hallway left to right; after a hijack segment 2
    starts at an unknown place of the mapped hallway and drives into the elevator lobby.

    ``start_x`` (default: drawn from the seed in [8, 14] m, that range cut to the allowed
    [1, turn - 10] m and moved down into it for short corridors) is where segment 2 starts.
    """
    length = 45.0 if length is None else float(length)
    if length < 30.0:
        raise MagslamError(f"simulate hallway-elevator: length must be >= 30 m, got {length}")
    opening = (length - 14.0, length - 11.0)
    plan = _hallway_plan(length, opening)
    turn_x = 0.5 * (opening[0] + opening[1])
    if start_x is None:
        # the default range, moved into the allowed one when the corridor is too short for it
        # (length 30 m allows only [1, 7.5] m): 6 m wide, ending at the last allowed start
        high = min(14.0, turn_x - 10.0)
        low = max(1.0, min(8.0, high - 6.0))
        start_x = float(rng.uniform(low, high))
    if not 1.0 <= start_x <= turn_x - 10.0:
        raise MagslamError(f"simulate hallway-elevator: start_x must be in [1, {turn_x - 10.0:g}] m, got {start_x}")
    h = HALLWAY_HALF_WIDTH
    seg1 = Route(np.array([(1.0, 0.0), (length - 1.0, 0.0)]))
    seg2 = Route(np.array([(start_x, 0.0), (turn_x, 0.0), (turn_x, h + 3.8)]), corner_radius=0.9)
    lobby = (opening[0] - 1.0, h, opening[1] + 1.0, h + 5.0)
    return plan.world("hallway-elevator", [seg1, seg2], period=HALLWAY_PERIOD, corridor=(0.0, length, 0.0),
                      lobby=lobby,
                      description=f"{length:g} m corridor with a 5 m x 5 m elevator lobby; hijack, then "
                                  f"segment 2 from x={start_x:.2f} m into the lobby")


def office_loop(rng: np.random.Generator, *, length: float | None = None, laps: float = 1) -> World:
    """A rectangular 20 m x 12 m loop of 2 m corridors around a block of six rooms, driven ``laps``
    times (default once; ``--set laps=2`` drives the same lane again, so a hijack in the second lap
    drops the robot where both its occupancy and its magnetic map have data).

    ``length`` is not used (the loop has a fixed size); it is accepted for a uniform signature.
    """
    if length is not None:
        raise MagslamError("simulate office-loop: the loop has a fixed size, length is not an option")
    if not (float(laps).is_integer() and 1 <= laps <= 10):
        raise MagslamError(f"simulate office-loop: laps must be a whole number in 1..10, got {laps}")
    W, H, c = 20.0, 12.0, 2.0
    plan = _Plan()
    # Outer wall with door recesses (offices on the far side).
    plan.hwall(0.0, 0.0, W, [(3.0, 4.0, 0.3), (9.0, 10.0, 0.3), (15.5, 16.5, 0.3)], side=-1.0)
    plan.hwall(H, 0.0, W, [(2.5, 3.5, 0.3), (11.0, 12.0, 0.3)], side=+1.0)
    plan.vwall(0.0, 0.0, H, [(5.0, 6.0, 0.3)], side=-1.0)
    plan.vwall(W, 0.0, H, [(4.0, 5.5, 0.3), (8.0, 9.0, 0.3)], side=+1.0)
    # Inner block: rooms behind open doorways (gaps) in the inner wall.
    plan.hwall(c, c, W - c, [(4.0, 5.0, None), (9.5, 10.5, None), (14.0, 15.0, None)])
    plan.hwall(H - c, c, W - c, [(5.0, 6.0, None), (12.0, 13.0, None)])
    plan.vwall(c, c, H - c, [(7.0, 8.0, None)])
    plan.vwall(W - c, c, H - c)
    plan.polyline([(7.0, c), (7.0, H - c)])
    plan.polyline([(13.0, c), (13.0, H - c)])
    plan.polyline([(c, 6.0), (W - c, 6.0)])
    # Furniture.
    plan.box(6.0, 0.05, 7.5, 0.5)            # bench
    plan.box(12.0, 0.05, 12.4, 0.45)         # trash can
    plan.box(W - 0.5, 2.5, W - 0.05, 3.5)    # cabinet
    plan.box(8.0, H - 0.5, 9.6, H - 0.05)    # copier
    plan.box(0.05, 9.0, 0.5, 9.4)            # trash can
    plan.box(3.0, 3.0, 4.0, 4.5)             # desk in a room
    plan.box(15.0, 7.0, 16.5, 8.0)           # desk in a room
    m = 1.0
    lap = [(W - m, m), (W - m, H - m), (m, H - m), (m, m)]
    route = Route(np.array([(4.0, m)] + lap * int(laps) + [(5.0, m)]), corner_radius=0.7)
    return plan.world("office-loop", [route], description="20 m x 12 m loop of 2 m corridors around six rooms"
                      + (f", driven {int(laps)} times" if laps > 1 else ""))


BUILDERS = {
    "hallway": hallway,
    "hallway-elevator": hallway_elevator,
    "office-loop": office_loop,
}


def build_world(name: str, rng: np.random.Generator, **options) -> World:
    """Build world ``name``; ``options`` are the builder's keyword options (None = default)."""
    try:
        builder = BUILDERS[name]
    except KeyError:
        raise MagslamError(f"simulate: unknown world {name!r}; choose from {', '.join(BUILDERS)}") from None
    return builder(rng, **{k: v for k, v in options.items() if v is not None})
