"""Magnetic map files: the planar-magnitude map as an uncompressed NumPy ``.npz``.

Format (``format_version`` 1), every array little-endian, no pickled objects:

=================  ============  ==============================================================
key                shape, dtype  meaning
=================  ============  ==============================================================
``format``         () str        ``"magslam-warp magnetic map"``
``format_version`` () int64      1
``mean``           (H, W) f4     mean planar magnitude sqrt(Bx^2 + By^2) per cell [``unit``],
                                 NaN where the cell holds no sample
``count``          (H, W) i4     samples per cell (0 where ``mean`` is NaN)
``origin``         (2,) f8       (x, y) [m] of the lower-left corner of cell (0, 0), map frame
``cell_size``      () f8         cell edge [m]
``unit``           () str        the magnetometer's unit (``"uT"``, or ``"sensor units"``)
=================  ============  ==============================================================

Row 0 is at ``y = origin[1]`` (the ROS ``OccupancyGrid`` convention, as the occupancy maps of
:mod:`magslam_warp.writers.rosmap`). The map holds the samples only; unknown cells are filled
when the map is loaded into the filter (``mag_fill_radius``), as while mapping.
"""

from __future__ import annotations

import io
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from magslam_warp.atomic import atomic_write
from magslam_warp.errors import MagslamError
from magslam_warp.npz_check import check_npy_member

FORMAT_NAME = "magslam-warp magnetic map"
FORMAT_VERSION = 1
MAX_CELLS = 64_000_000
"""Largest map accepted [cells]."""


@dataclass
class MagneticMap:
    """A saved planar-magnitude map.

    Attributes:
        mean: Mean per cell [unit], (H, W) float32, NaN unknown.
        count: Samples per cell, (H, W) int32.
        origin_x: x of the corner of cell (0, 0) [m].
        origin_y: y of the corner of cell (0, 0) [m].
        cell_size: Cell edge [m].
        unit: The magnetometer's unit.
    """

    mean: np.ndarray
    count: np.ndarray
    origin_x: float
    origin_y: float
    cell_size: float
    unit: str = "uT"

    @property
    def height(self) -> int:
        return int(self.mean.shape[0])

    @property
    def width(self) -> int:
        return int(self.mean.shape[1])


def magnetic_map_from_samples(xy: np.ndarray, values: np.ndarray, cell_size: float, *, margin: float = 1.0,
                              unit: str = "uT") -> MagneticMap:
    """Mean of the samples per cell, on a grid covering them plus ``margin`` [m] (NaN samples dropped).

    Raises:
        MagslamError: no finite sample, or a cell size that is not > 0.
    """
    if not (cell_size > 0 and np.isfinite(cell_size)):
        raise MagslamError(f"magnetic map: cell size must be > 0, got {cell_size}")
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    values = np.asarray(values, np.float64).reshape(-1)
    ok = np.all(np.isfinite(xy), axis=1) & np.isfinite(values)
    if not ok.any():
        raise MagslamError("magnetic map: no sample with a finite position and value")
    xy, values = xy[ok], values[ok]
    lo = np.floor((xy.min(axis=0) - margin) / cell_size) * cell_size
    hi = xy.max(axis=0) + margin
    w = int(np.ceil((hi[0] - lo[0]) / cell_size))
    h = int(np.ceil((hi[1] - lo[1]) / cell_size))
    col = np.floor((xy[:, 0] - lo[0]) / cell_size).astype(np.int64)
    row = np.floor((xy[:, 1] - lo[1]) / cell_size).astype(np.int64)
    total = np.zeros(h * w)
    count = np.zeros(h * w, np.int64)
    np.add.at(total, row * w + col, values)
    np.add.at(count, row * w + col, 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    return MagneticMap(mean.reshape(h, w).astype(np.float32), count.reshape(h, w).astype(np.int32),
                       float(lo[0]), float(lo[1]), float(cell_size), unit)


def write_magnetic_map(path: str | os.PathLike, m: MagneticMap) -> Path:
    """Write ``m`` to ``path`` (atomic: a temporary file, then a rename)."""
    buf = io.BytesIO()
    np.savez(buf, format=np.array(FORMAT_NAME), format_version=np.array(FORMAT_VERSION, np.int64),
             mean=np.ascontiguousarray(m.mean, np.float32), count=np.ascontiguousarray(m.count, np.int32),
             origin=np.array([m.origin_x, m.origin_y], np.float64), cell_size=np.array(m.cell_size, np.float64),
             unit=np.array(str(m.unit)))
    path = Path(path)
    with atomic_write(path, "wb") as fh:
        fh.write(buf.getvalue())
    return path


def read_magnetic_map(path: str | os.PathLike) -> MagneticMap:
    """Read a magnetic map written by :func:`write_magnetic_map`.

    Raises:
        MagslamError: ``<file>: <what>`` for a file that is not such a map (not a zip of ``.npy``,
            a missing key, wrong shapes or types, a compressed member, inconsistent values).
    """
    path = Path(path)
    try:
        size = path.stat().st_size
        with zipfile.ZipFile(path) as zf:
            for info in zf.infolist():
                if info.compress_type != zipfile.ZIP_STORED or info.file_size > size:
                    raise MagslamError(f"{path}: member {info.filename} is compressed or larger than the file; "
                                       "magnetic maps are stored uncompressed")
                check_npy_member(path, zf, info)
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except MagslamError:
        raise
    except FileNotFoundError:
        raise MagslamError(f"{path}: no such file") from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise MagslamError(f"{path}: not a magnetic map (.npz): {exc}") from None
    need = ("format", "format_version", "mean", "count", "origin", "cell_size", "unit")
    missing = [k for k in need if k not in data]
    if missing:
        raise MagslamError(f"{path}: not a magnetic map: missing {', '.join(missing)}")
    if str(data["format"]) != FORMAT_NAME:
        raise MagslamError(f"{path}: not a magnetic map (format {str(data['format'])[:40]!r})")
    if data["format_version"].shape != () or int(data["format_version"]) != FORMAT_VERSION:
        raise MagslamError(f"{path}: magnetic map version {data['format_version']!r}, this reader knows {FORMAT_VERSION}")
    mean, count = data["mean"], data["count"]
    if mean.ndim != 2 or mean.dtype != np.float32 or count.shape != mean.shape or count.dtype != np.int32:
        raise MagslamError(f"{path}: mean must be (H, W) float32 and count the same shape, int32")
    if mean.size == 0 or mean.size > MAX_CELLS:
        raise MagslamError(f"{path}: a map of {mean.shape} cells (need 1..{MAX_CELLS})")
    origin, cell = data["origin"], data["cell_size"]
    if origin.shape != (2,) or not np.all(np.isfinite(origin)) or cell.shape != () or not (float(cell) > 0):
        raise MagslamError(f"{path}: origin must be two finite numbers and cell_size > 0")
    if np.any(np.isinf(mean)) or np.any((count > 0) != np.isfinite(mean)) or np.any(count < 0):
        raise MagslamError(f"{path}: mean must be finite exactly where count > 0")
    return MagneticMap(mean, count, float(origin[0]), float(origin[1]), float(cell), str(data["unit"]))
