"""Ray-casting benchmark: rays/s of kernels/raycast.py on an occupancy image, checked against NumPy.

N random queries (x, y, theta) are drawn in the free cells of the map (a uniform point inside a
uniformly chosen free cell, a uniform angle), cast up to a maximum range given in cells, and
timed per launch (CUDA events on a GPU, the process's CPU time on the CPU, after a warm-up
launch that compiles the kernel). A random sample of the results is compared with :func:`reference_cast`, an
exact grid traversal in float64 NumPy with the kernel's conventions; every marched result is also
compared with the plain traversal kernel (``dda``) on the same queries.

Methods: ``dda`` (:func:`~magslam_warp.kernels.raycast.cast_ray`, the engine's cast, on a byte
grid), ``march`` (:func:`~magslam_warp.kernels.raycast.cast_ray_marched` on a row-major
chessboard distance field, jumps of d - 1 cells), ``march-exit`` (jumps to the exit of the free
square), ``march-exit-tiled`` (the same on the field in 8 x 8 tiles) and ``two-level``
(free-square jumps on a 4 x 4 block field first, the cell field only next to obstacles) and
``persistent`` (``march-exit`` with many rays per thread in one flat loop, so a warp's lanes do
not wait for its longest ray) and ``interleave4`` (``march-exit`` with four rays stepped in turn per
thread, so a CPU core overlaps their dependent loads).

Run as ``python benchmarks/bench_raycast.py [IMAGE] [options]`` or ``magslam-warp bench raycast``.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_common import append_markdown, format_table  # noqa: E402

from magslam_warp.errors import MagslamError, input_error  # noqa: E402

DEFAULT_MAP = Path(__file__).resolve().parent / "maps" / "floor-5cm.png"
METHODS = ("dda", "march", "march-exit", "march-exit-tiled", "two-level", "persistent", "interleave4")
EXACT_CELLS = 1.0e-2
"""A result is counted exact when it is within this many cells of the float64 reference (the float32
rounding of a 500-cell ray is about 1e-3 cell)."""


# --- map input -----------------------------------------------------------------------------
def load_occupancy_image(path: str | Path, threshold: float = 0.5) -> np.ndarray:
    """Occupancy of a PNG or PGM map image: True where the pixel is dark (< threshold x white).

    Returns:
        bool (H, W) with row = y index counted from the bottom of the image (the image's top row
        is the largest y), column = x index.

    Raises:
        MagslamError: Unreadable file, not a PNG/PGM image, or a map with no free cell.
    """
    path = Path(path)
    if not 0.0 < threshold < 1.0:
        raise MagslamError(f"{path}: threshold {threshold} must lie strictly between 0 and 1")
    if not path.is_file():
        raise input_error(path, "map image not found")
    if path.suffix.lower() not in (".png", ".pgm"):
        raise input_error(path, f"unsupported map image type {path.suffix or '(none)'}; use .png or .pgm")
    from magslam_warp.writers.rosmap import read_map_image

    grey, _ = read_map_image(path)
    occ = grey < threshold
    if occ.all():
        raise input_error(path, f"no free cell (every pixel is darker than {threshold} of white)")
    return np.ascontiguousarray(occ[::-1])


def chessboard_distance(occ: np.ndarray, cap: int = 255) -> np.ndarray:
    """Chessboard (L-infinity) distance in cells from each cell to the nearest occupied one.

    Two raster passes (up, then down), each propagating from the row before through the
    3-neighbourhood and then along the row in both directions with running minima; exact for
    the chessboard metric. Cells outside the grid count as free.

    Returns:
        uint8 (H, W), 0 on occupied cells, capped at ``cap`` (<= 255).
    """
    h, w = occ.shape
    d = np.where(occ, 0, cap).astype(np.int64)
    xs = np.arange(w)

    def relax(row, prev):
        near = prev.copy()
        near[1:] = np.minimum(near[1:], prev[:-1])
        near[:-1] = np.minimum(near[:-1], prev[1:])
        row = np.minimum(row, near + 1)
        row = np.minimum.accumulate(row - xs) + xs
        return np.minimum.accumulate((row + xs)[::-1])[::-1] - xs

    d[0] = relax(d[0], np.full(w, cap, np.int64))
    for y in range(1, h):
        d[y] = relax(d[y], d[y - 1])
    for y in range(h - 2, -1, -1):
        d[y] = relax(d[y], d[y + 1])
    return np.minimum(d, cap).astype(np.uint8)


def block_field(occ: np.ndarray, block: int = 4) -> np.ndarray:
    """Chessboard distance in blocks between ``block`` x ``block`` blocks (0: the block holds an
    occupied cell), uint8 (ceil(H / block), ceil(W / block))."""
    h, w = occ.shape
    bh, bw = -(-h // block), -(-w // block)
    padded = np.zeros((bh * block, bw * block), bool)
    padded[:h, :w] = occ
    return chessboard_distance(padded.reshape(bh, block, bw, block).any(axis=(1, 3)))


def tile_field(values: np.ndarray, tile: int = 8) -> np.ndarray:
    """The (H, W) array in ``tile`` x ``tile`` tiles, tiles row-major, cells row-major inside (flat)."""
    h, w = values.shape
    th, tw = -(-h // tile), -(-w // tile)
    padded = np.full((th * tile, tw * tile), 255, values.dtype)
    padded[:h, :w] = values
    return np.ascontiguousarray(padded.reshape(th, tile, tw, tile).transpose(0, 2, 1, 3)).ravel()


def random_free_queries(occ: np.ndarray, count: int, cell_size: float, rng: np.random.Generator) -> np.ndarray:
    """``count`` (x [m], y [m], theta [rad]) float32 queries, uniform in the free cells of ``occ``."""
    free = np.flatnonzero(~occ.ravel())
    pick = free[rng.integers(0, free.size, size=count)]
    iy, ix = np.divmod(pick, occ.shape[1])
    q = np.empty((count, 3), np.float32)
    q[:, 0] = (ix + rng.random(count)) * cell_size
    q[:, 1] = (iy + rng.random(count)) * cell_size
    q[:, 2] = rng.uniform(-math.pi, math.pi, count)
    return q


def reference_cast(occ: np.ndarray, queries: np.ndarray, cell_size: float, max_range: float) -> np.ndarray:
    """Exact grid traversal in float64 NumPy (Amanatides & Woo), the kernels' conventions.

    The map's cell (0, 0) has its corner at the world origin. A ray stops at the boundary where
    it enters the first occupied cell (0 when it starts in one); leaving the grid or reaching
    ``max_range`` gives ``max_range``. Ties (a ray through a cell corner) step in y first, as the
    kernels do. Origins must lie inside the grid.

    Returns:
        Ranges [m], float64 (n,).
    """
    h, w = occ.shape
    q = queries.astype(np.float64)
    inv = 1.0 / cell_size
    gx, gy = q[:, 0] * inv, q[:, 1] * inv
    if np.any((gx < 0) | (gx >= w) | (gy < 0) | (gy >= h)):
        raise ValueError("reference_cast: every origin must lie inside the grid")
    angle = q[:, 2].astype(np.float32).astype(np.float64)
    dx, dy = np.cos(angle), np.sin(angle)
    max_cells = max_range * inv
    with np.errstate(divide="ignore"):
        inv_dx = np.where(dx != 0, 1.0 / dx, np.inf)
        inv_dy = np.where(dy != 0, 1.0 / dy, np.inf)
    ox = (dx > 0).astype(np.float64)
    oy = (dy > 0).astype(np.float64)
    sx = np.where(dx < 0, -1, 1)
    sy = np.where(dy < 0, -1, 1)
    ix, iy = np.floor(gx).astype(np.int64), np.floor(gy).astype(np.int64)
    t = np.zeros(len(q))
    out = np.full(len(q), max_cells)
    live = np.arange(len(q))
    for _ in range(int(2 * max_cells) + 4):
        if live.size == 0:
            break
        hit = occ[iy[live], ix[live]]
        out[live[hit]] = t[live[hit]]
        live = live[~hit]
        with np.errstate(invalid="ignore"):
            tx = np.where(dx[live] != 0, (ix[live] + ox[live] - gx[live]) * inv_dx[live], np.inf)
            ty = np.where(dy[live] != 0, (iy[live] + oy[live] - gy[live]) * inv_dy[live], np.inf)
        step_x = tx < ty
        t[live] = np.where(step_x, tx, ty)
        ix[live] += np.where(step_x, sx[live], 0)
        iy[live] += np.where(step_x, 0, sy[live])
        done = (t[live] >= max_cells) | (ix[live] < 0) | (ix[live] >= w) | (iy[live] < 0) | (iy[live] >= h)
        live = live[~done]   # out[] already holds max_cells for these
    return out * cell_size


# --- the benchmark -------------------------------------------------------------------------
@dataclass
class RaycastRow:
    method: str
    rays: int
    seconds_per_launch: float
    rays_per_s: float
    exact: float            # fraction of the sample within EXACT_CELLS of the float64 reference
    within_one: float       # fraction of the sample within one cell of it
    max_error_cells: float  # largest |kernel - reference| over the sample [cells]
    vs_dda_within_one: float | None = None   # fraction of ALL rays within one cell of the dda kernel


@dataclass
class RaycastResult:
    image: str
    width: int
    height: int
    cell_size: float
    max_range_cells: float
    device: str
    sample: int
    mean_range_cells: float
    rows: list[RaycastRow] = field(default_factory=list)
    transfer: tuple[str, int, float] | None = None   # (method, rays, rays/s with host transfers)

    def table(self) -> str:
        header = ["method", "rays", "ms/launch", "rays/s", "exact", "<= 1 cell", "max err [cells]",
                  "all rays <= 1 cell of dda"]
        rows = [[r.method, f"{r.rays:,}", f"{1e3 * r.seconds_per_launch:.3f}", f"{r.rays_per_s:.3e}",
                 f"{100 * r.exact:.2f}%", f"{100 * r.within_one:.2f}%", f"{r.max_error_cells:.3g}",
                 "-" if r.vs_dda_within_one is None else f"{100 * r.vs_dda_within_one:.4f}%"] for r in self.rows]
        return format_table(header, rows)

    def summary(self) -> str:
        text = (f"map {self.image}: {self.width} x {self.height} cells at {self.cell_size} m; max range "
                f"{self.max_range_cells:g} cells; random free-space queries; mean exact range "
                f"{self.mean_range_cells:.1f} cells; sample of {self.sample} rays checked against the float64 "
                f"NumPy traversal (exact = within {EXACT_CELLS:g} cell)")
        if self.transfer is not None:
            m, n, rate = self.transfer
            text += f"; with host transfers ({m}, {n:,} queries in, ranges out): {rate:.3e} rays/s"
        return text


def _time_launches(launch, device, repeats: int) -> float:
    """Median seconds of one launch (after one warm-up launch)."""
    import warp as wp

    launch()
    wp.synchronize_device(device)
    times = []
    d = wp.get_device(device)
    for _ in range(repeats):
        if d.is_cuda:
            start, end = wp.Event(device, enable_timing=True), wp.Event(device, enable_timing=True)
            wp.record_event(start)
            launch()
            wp.record_event(end)
            wp.synchronize_event(end)
            times.append(wp.get_event_elapsed_time(start, end) / 1e3)
        else:
            # CPU time of this process (Warp runs CPU kernels on the calling thread): what one
            # thread costs, without the waits that other processes on a shared machine add
            t0 = time.process_time()
            launch()
            times.append(time.process_time() - t0)
    return statistics.median(times)


def run_raycast(image: str | Path = DEFAULT_MAP, *, resolution: float = 0.05, rays: int | None = None,
                max_range_cells: float = 500.0, device: str = "auto", repeats: int | None = None,
                sample: int = 4096, seed: int = 0, methods=METHODS, block_dim: int = 256,
                threshold: float = 0.5, transfer_rays: int = 200_000) -> RaycastResult:
    """Time every method on the map and check a sample of its results (see the module docstring).

    Args:
        image: PNG or PGM occupancy image (dark = occupied).
        resolution: Cell size [m].
        rays: Queries per launch (default 2**24 on CUDA, 2**18 on the CPU).
        max_range_cells: Maximum range [cells].
        device: Warp device (``auto``, ``cpu``, ``cuda:N``).
        repeats: Timed launches per method (median taken; default 20 on CUDA, 3 on the CPU).
        sample: Rays checked against the NumPy reference.
        seed: Seed of the queries and the sample.
        methods: Subset of :data:`METHODS`.
        block_dim: CUDA threads per block.
        threshold: Pixels darker than this fraction of white are occupied.
        transfer_rays: Queries of the extra timing that includes host-device transfers (0: skip).
    """
    import warp as wp

    from magslam_warp.engine import resolve_device
    from magslam_warp.kernels.raycast import (launch_cast_rays, launch_cast_rays_interleaved,
                                              launch_cast_rays_marched, launch_cast_rays_persistent,
                                              launch_cast_rays_two_level)

    bad = [m for m in methods if m not in METHODS]
    if bad or not methods:
        raise MagslamError(f"unknown ray-casting method(s) {', '.join(bad) or '(none)'}; choose from {', '.join(METHODS)}")
    if not (resolution > 0 and math.isfinite(resolution)):
        raise MagslamError(f"resolution {resolution}: must be a positive number of metres")
    if not max_range_cells > 0:
        raise MagslamError(f"max range {max_range_cells}: must be > 0 cells")
    dev = resolve_device(device)
    cuda = wp.get_device(dev).is_cuda
    rays = int(rays if rays is not None else (1 << 24 if cuda else 1 << 18))
    repeats = int(repeats if repeats is not None else (20 if cuda else 3))
    if rays < 1 or repeats < 1 or sample < 1:
        raise MagslamError("rays, repeats and sample must be >= 1")
    occ = load_occupancy_image(image, threshold)
    h, w = occ.shape
    rng = np.random.default_rng(seed)
    queries = random_free_queries(occ, rays, resolution, rng)
    max_range = max_range_cells * resolution
    pick = rng.choice(rays, size=min(sample, rays), replace=False)
    ref = reference_cast(occ, queries[pick], resolution, max_range) / resolution
    field_rows = chessboard_distance(occ)
    tiled = tile_field(field_rows)
    grids = {"dda": occ.astype(np.uint8).ravel(), "march": field_rows.ravel(), "march-exit": field_rows.ravel(),
             "march-exit-tiled": tiled, "two-level": field_rows.ravel(), "persistent": field_rows.ravel(),
             "interleave4": field_rows.ravel()}
    coarse = wp.array(block_field(occ).ravel(), dtype=wp.uint8, device=dev)

    q_dev = wp.array(queries, dtype=wp.vec3, device=dev)
    out = wp.empty(rays, dtype=wp.float32, device=dev)
    result = RaycastResult(str(image), w, h, resolution, float(max_range_cells), dev, len(pick), float(ref.mean()))
    launchers = {}
    dda_ranges = None
    for method in (["dda"] if "dda" not in methods else []) + list(methods):
        grid = wp.array(grids[method], dtype=wp.uint8, device=dev)
        common = dict(width=w, height=h, origin_x=0.0, origin_y=0.0, cell_size=resolution, max_range=max_range,
                      device=dev, block_dim=block_dim)
        if method == "dda":
            def launch(g=grid, qd=q_dev, o=out, c=common):
                launch_cast_rays(g, qd, o, **c)
        elif method == "two-level":
            def launch(g=grid, qd=q_dev, o=out, c=common):
                launch_cast_rays_two_level(coarse, g, qd, o, **c)
        elif method == "persistent":
            def launch(g=grid, qd=q_dev, o=out, c=common):
                launch_cast_rays_persistent(g, qd, o, **c)
        elif method == "interleave4":
            def launch(g=grid, qd=q_dev, o=out, c=common):
                launch_cast_rays_interleaved(g, qd, o, **c)
        else:
            def launch(g=grid, qd=q_dev, o=out, c=common, tiled=method.endswith("-tiled"),
                       square=method.startswith("march-exit")):
                launch_cast_rays_marched(g, qd, o, tiled=tiled, square=square, **c)
        launchers[method] = (launch, grid, common)
        out.fill_(float("nan"))
        seconds = _time_launches(launch, dev, repeats if method in methods else 1)
        got = out.numpy() / resolution
        if np.isnan(got).any():
            raise RuntimeError(f"{method}: {int(np.isnan(got).sum())} rays were not written")
        if method == "dda":
            dda_ranges = got.copy()
            if method not in methods:
                continue
        err = np.abs(got[pick].astype(np.float64) - ref)
        row = RaycastRow(method, rays, seconds, rays / seconds, float(np.mean(err <= EXACT_CELLS)),
                         float(np.mean(err <= 1.0)), float(err.max()))
        if method != "dda":
            row.vs_dda_within_one = float(np.mean(np.abs(got - dda_ranges) <= 1.0))
        result.rows.append(row)
    if transfer_rays > 0:
        best = max(result.rows, key=lambda r: r.rays_per_s)
        launch_fn, grid, common = launchers[best.method]
        host = queries[:min(transfer_rays, rays)]
        times = []
        for i in range(repeats + 1):
            wp.synchronize_device(dev)
            t0 = time.perf_counter()
            qd = wp.array(host, dtype=wp.vec3, device=dev)
            o = wp.empty(len(host), dtype=wp.float32, device=dev)
            launch_fn(grid, qd, o, common)
            o.numpy()
            if i:
                times.append(time.perf_counter() - t0)
        result.transfer = (best.method, len(host), len(host) / statistics.median(times))
    return result


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description="Ray-casting rays/s on an occupancy image, checked against NumPy.")
    p.add_argument("image", nargs="?", default=str(DEFAULT_MAP))
    p.add_argument("--resolution", type=float, default=0.05)
    p.add_argument("--rays", type=int, default=None)
    p.add_argument("--max-range", type=float, default=500.0, help="cells")
    p.add_argument("--device", default="auto")
    p.add_argument("--repeats", type=int, default=None)
    p.add_argument("--sample", type=int, default=4096)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--methods", default=",".join(METHODS))
    p.add_argument("--block-dim", type=int, default=256)
    p.add_argument("--transfer-rays", type=int, default=200_000)
    p.add_argument("--append", default=None, help="append the table to this Markdown file")
    return p


def main(argv: list[str] | None = None) -> None:
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING   # Warp 1.19 dropped config.quiet
    args = build_parser().parse_args(argv)
    try:
        res = run_raycast(args.image, resolution=args.resolution, rays=args.rays, max_range_cells=args.max_range,
                          device=args.device, repeats=args.repeats, sample=args.sample, seed=args.seed,
                          methods=tuple(m for m in args.methods.split(",") if m), block_dim=args.block_dim,
                          transfer_rays=args.transfer_rays)
    except MagslamError as exc:
        print(f"bench_raycast: error: {exc}", file=sys.stderr)
        sys.exit(2)
    print(res.summary())
    print(res.table())
    if args.append:
        append_markdown(args.append, "Ray casting", res.device, res.table(), res.summary())


if __name__ == "__main__":
    main()
