"""Draw the benchmarks' 5 cm building floor: an 80 m x 50 m office floor of corridors and rooms.

The map is what ray casting meets in a real building: 2.5 m corridors (three vertical, two
horizontal), rooms of 4-7 m with 15 cm partition walls and a 1 m door each, desks and cabinets in
the rooms, columns on an 8 m grid, benches along the corridors, and a 30 cm outer wall. Ray lengths
therefore range from a few cells (next to furniture) to the 500-cell maximum (down a corridor).
The drawing is deterministic (seeded), so ``python benchmarks/make_map.py`` rewrites the same PNG.

Usage: ``python benchmarks/make_map.py [OUT.png] [--seed N]`` (default ``benchmarks/maps/floor-5cm.png``).
PNG: 8-bit grey, 0 = occupied, 254 = free, row 0 = the top (largest y) of the floor, 0.05 m per pixel.
"""

from __future__ import annotations

import argparse
import io
from pathlib import Path

import numpy as np

CELL = 0.05
WIDTH_M, HEIGHT_M = 80.0, 50.0
WALL = 0.15
OUTER = 0.3
CORRIDOR = 2.5
VERTICAL_CORRIDORS = (20.0, 40.0, 60.0)
HORIZONTAL_CORRIDORS = (12.5, 37.5)


def draw_floor(seed: int = 5) -> np.ndarray:
    """Occupancy of the floor, bool (H, W), row = y index from the bottom, 0.05 m cells."""
    rng = np.random.default_rng(seed)
    h, w = int(round(HEIGHT_M / CELL)), int(round(WIDTH_M / CELL))
    occ = np.ones((h, w), bool)

    def rect(x0, y0, x1, y1, value):
        i0, i1 = int(round(x0 / CELL)), int(round(x1 / CELL))
        j0, j1 = int(round(y0 / CELL)), int(round(y1 / CELL))
        occ[max(j0, 0):max(min(j1, h), 0), max(i0, 0):max(min(i1, w), 0)] = value

    half = CORRIDOR / 2
    for xc in VERTICAL_CORRIDORS:
        rect(xc - half, OUTER, xc + half, HEIGHT_M - OUTER, False)
    for yc in HORIZONTAL_CORRIDORS:
        rect(OUTER, yc - half, WIDTH_M - OUTER, yc + half, False)
    xs = [OUTER] + [v for xc in VERTICAL_CORRIDORS for v in (xc - half, xc + half)] + [WIDTH_M - OUTER]
    ys = [OUTER] + [v for yc in HORIZONTAL_CORRIDORS for v in (yc - half, yc + half)] + [HEIGHT_M - OUTER]
    rooms = []
    for bx0, bx1 in zip(xs[0::2], xs[1::2]):
        for by0, by1 in zip(ys[0::2], ys[1::2]):
            rows = [(by0, by1)] if by1 - by0 < 14 else [(by0, (by0 + by1) / 2), ((by0 + by1) / 2, by1)]
            x = bx0
            cuts = [bx0]
            while bx1 - x > 9:
                x += rng.uniform(4.0, 7.0)
                cuts.append(x)
            cuts.append(bx1)
            for rx0, rx1 in zip(cuts[:-1], cuts[1:]):
                for ry0, ry1 in rows:
                    # walls: WALL on the block's border (facing a corridor or the outer wall), WALL/2 inside
                    lx = WALL if rx0 == bx0 else WALL / 2
                    hx = WALL if rx1 == bx1 else WALL / 2
                    ly = WALL if ry0 == by0 else WALL / 2
                    hy = WALL if ry1 == by1 else WALL / 2
                    box = (rx0 + lx, ry0 + ly, rx1 - hx, ry1 - hy)
                    rect(*box, False)
                    # door towards the nearer horizontal corridor (the block border it touches)
                    to_top = ry1 == by1 and by1 < HEIGHT_M - OUTER
                    to_bottom = ry0 == by0 and by0 > OUTER
                    door_x = rng.uniform(box[0] + 0.3, box[2] - 1.3)
                    if to_top or not to_bottom:
                        rect(door_x, box[3] - 0.01, door_x + 1.0, ry1 + 0.01, False)
                    else:
                        rect(door_x, ry0 - 0.01, door_x + 1.0, box[1] + 0.01, False)
                    rooms.append((box, door_x))
    for box, door_x in rooms:
        x0, y0, x1, y1 = box
        for _ in range(int(rng.integers(2, 8))):
            dw, dh = rng.uniform(0.6, 2.0), rng.uniform(0.5, 0.9)
            if rng.random() < 0.5:
                dw, dh = dh, dw
            if x1 - x0 < dw + 1.0 or y1 - y0 < dh + 1.0:
                continue
            fx, fy = rng.uniform(x0 + 0.4, x1 - dw - 0.4), rng.uniform(y0 + 0.4, y1 - dh - 0.4)
            if fx < door_x + 2.2 and fx + dw > door_x - 1.2:   # keep the door free
                continue
            rect(fx, fy, fx + dw, fy + dh, True)
    for cx in np.arange(8.0, WIDTH_M, 8.0):
        for cy in np.arange(8.0, HEIGHT_M, 8.0):
            if min(abs(cx - v) for v in VERTICAL_CORRIDORS) > half + 0.5 and \
                    min(abs(cy - v) for v in HORIZONTAL_CORRIDORS) > half + 0.5:
                rect(cx - 0.2, cy - 0.2, cx + 0.2, cy + 0.2, True)
    for xc in VERTICAL_CORRIDORS:
        for y in np.arange(3.0, HEIGHT_M - 3.0, 7.0):
            side = xc - half if rng.random() < 0.5 else xc + half - 0.4
            rect(side, y, side + 0.4, y + 1.2, True)
    for yc in HORIZONTAL_CORRIDORS:
        for x in np.arange(3.0, WIDTH_M - 3.0, 7.0):
            side = yc - half if rng.random() < 0.5 else yc + half - 0.4
            rect(x, side, x + 1.2, side + 0.4, True)
    return occ


def to_png_bytes(occ: np.ndarray) -> bytes:
    """8-bit grey PNG of an occupancy grid (row 0 of the image = the top row, largest y)."""
    from PIL import Image

    pixels = np.where(occ[::-1], 0, 254).astype(np.uint8)
    buf = io.BytesIO()
    Image.fromarray(pixels, mode="L").save(buf, format="PNG", optimize=True)
    return buf.getvalue()


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", nargs="?", default=str(Path(__file__).parent / "maps" / "floor-5cm.png"))
    parser.add_argument("--seed", type=int, default=5)
    args = parser.parse_args(argv)
    from magslam_warp.atomic import atomic_write_bytes

    occ = draw_floor(args.seed)
    atomic_write_bytes(args.out, to_png_bytes(occ))
    print(f"wrote {args.out}: {occ.shape[1]} x {occ.shape[0]} cells at {CELL} m, "
          f"{100 * occ.mean():.1f}% occupied")


if __name__ == "__main__":
    main()
