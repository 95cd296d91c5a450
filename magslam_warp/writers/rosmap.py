"""Occupancy maps in the ROS ``map_server`` convention: an 8-bit PGM image plus a YAML file.

Maps are written as PGM and read back from any image map_server takes (PGM, PNG, ...) with
Pillow, as map_server reads them with its image library.

The writer follows what ``map_saver`` produces in trinary mode: a cell whose occupancy
probability ``p = 1 - 1 / (1 + exp(logodds))`` exceeds ``occupied_thresh`` (0.65) is black (0),
one below ``free_thresh`` (0.196) is white (254), anything else, unknown cells (log-odds 0,
p = 0.5) included, is grey (205). ``map_server`` reads a pixel value ``v`` back as
``p = (255 - v) / 255`` (``negate: 0``), so 0 -> 100 (occupied), 254 -> 0 (free) and
205 -> -1 (unknown, because 50/255 is just above 0.196).

Orientation: grid arrays here have row 0 at the bottom (``y = origin_y``), as in ROS's
``nav_msgs/OccupancyGrid``; the PGM's first row is the top of the map, so the image is the
grid flipped upside down. ``origin`` in the YAML is the world pose of the lower-left corner of
cell (0, 0): ``[origin_x, origin_y, 0.0]``.
"""

from __future__ import annotations

import math
import os
import re
import warnings
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from magslam_warp.atomic import atomic_write
from magslam_warp.errors import MagslamError, input_error

OCCUPIED_THRESH = 0.65
FREE_THRESH = 0.196
PIXEL_OCCUPIED = 0
PIXEL_FREE = 254
PIXEL_UNKNOWN = 205


def logodds_to_probability(logodds: np.ndarray) -> np.ndarray:
    """Occupancy probability ``1 - 1 / (1 + exp(l))`` of log-odds ``l`` (float64, same shape)."""
    l = np.clip(np.asarray(logodds, dtype=np.float64), -700.0, 700.0)
    return 1.0 - 1.0 / (1.0 + np.exp(l))


def logodds_to_trinary(logodds: np.ndarray, occupied_thresh: float = OCCUPIED_THRESH,
                       free_thresh: float = FREE_THRESH) -> np.ndarray:
    """Trinary occupancy (int8: 100 occupied, 0 free, -1 unknown) of a log-odds grid.

    NaN log-odds count as unknown.
    """
    logodds = np.asarray(logodds, dtype=np.float64)
    p = logodds_to_probability(np.nan_to_num(logodds, nan=0.0))
    out = np.full(logodds.shape, -1, np.int8)
    out[p > occupied_thresh] = 100
    out[p < free_thresh] = 0
    return out


def write_ros_map(path_stem: str | os.PathLike, logodds: np.ndarray, grid) -> tuple[Path, Path]:
    """Write ``<stem>.pgm`` and ``<stem>.yaml`` for a log-odds occupancy grid.

    Args:
        path_stem: Output path without suffix (a ``.pgm``/``.yaml`` suffix given is dropped).
        logodds: Log-odds occupancy, shape (height, width), row 0 at ``y = grid.origin_y``.
        grid: The grid's geometry: ``origin_x``, ``origin_y`` [m] of the corner of cell (0, 0),
            ``cell_size`` [m] (any object with these attributes, e.g. the engine's GridSpec).

    Returns:
        The paths of the PGM and the YAML file.
    """
    logodds = np.asarray(logodds)
    if logodds.ndim != 2 or logodds.size == 0:
        raise MagslamError(f"write_ros_map: need a non-empty 2-D grid, got shape {logodds.shape}")
    stem = Path(path_stem)
    if stem.suffix in (".pgm", ".yaml", ".yml"):
        stem = stem.with_suffix("")
    pgm_path, yaml_path = stem.with_name(stem.name + ".pgm"), stem.with_name(stem.name + ".yaml")
    trinary = logodds_to_trinary(logodds)
    pixels = np.full(trinary.shape, PIXEL_UNKNOWN, np.uint8)
    pixels[trinary == 100] = PIXEL_OCCUPIED
    pixels[trinary == 0] = PIXEL_FREE
    height, width = pixels.shape
    with atomic_write(pgm_path, "wb") as fh:
        fh.write(f"P5\n# magslam-warp occupancy map, {float(grid.cell_size):.6g} m/pixel\n"
                 f"{width} {height}\n255\n".encode("ascii"))
        fh.write(np.ascontiguousarray(pixels[::-1]).tobytes())
    text = (f"image: {pgm_path.name}\n"
            f"resolution: {_num(grid.cell_size)}\n"
            f"origin: [{_num(grid.origin_x)}, {_num(grid.origin_y)}, 0.0]\n"
            "negate: 0\n"
            f"occupied_thresh: {OCCUPIED_THRESH}\n"
            f"free_thresh: {FREE_THRESH}\n"
            "mode: trinary\n")
    with atomic_write(yaml_path, "w") as fh:
        fh.write(text)
    return pgm_path, yaml_path


def read_ros_map(yaml_path: str | os.PathLike) -> tuple[np.ndarray, float, tuple[float, float, float]]:
    """Read a map_server map: the YAML and the image it names (PGM, PNG, or any image Pillow reads).

    Pixels are read as map_server reads them: a colour image is the mean of its colour channels;
    ``p = (255 - v) / 255`` is the occupancy probability of grey value ``v`` (``negate: 1``:
    ``p = v / 255``); ``p > occupied_thresh`` is occupied (100), ``p < free_thresh`` free (0),
    anything between unknown (-1, ``mode: trinary``) or scaled to 0-99 (``mode: scale``, where a
    transparent pixel stays unknown); ``mode: raw`` gives the grey values themselves.

    Returns:
        ``(occupancy, resolution, origin)``: occupancy int8 (height, width) with -1 unknown,
        0 free, 100 occupied, row 0 at the bottom (the image's last row); resolution [m/cell];
        origin ``(x [m], y [m], yaw [rad])`` of the lower-left corner.
    """
    yaml_path = Path(yaml_path)
    meta = _parse_yaml(yaml_path)
    for key in ("image", "resolution", "origin"):
        if key not in meta:
            raise input_error(yaml_path, f"missing key {key!r} (map_server needs image, resolution, origin)")
    image = meta["image"]
    if not isinstance(image, str) or not image:
        raise input_error(yaml_path, "'image' must be a file name")
    resolution = _float(meta, "resolution", yaml_path)
    if not resolution > 0:
        raise input_error(yaml_path, f"resolution must be > 0, got {resolution}")
    origin = meta["origin"]
    if not (isinstance(origin, list) and len(origin) == 3 and all(isinstance(v, float) for v in origin)):
        raise input_error(yaml_path, "origin must be a list of three numbers [x, y, yaw]")
    negate = int(_float(meta, "negate", yaml_path, default=0.0))
    occupied = _float(meta, "occupied_thresh", yaml_path, default=OCCUPIED_THRESH)
    free = _float(meta, "free_thresh", yaml_path, default=FREE_THRESH)
    mode = meta.get("mode", "trinary")
    if mode not in ("trinary", "scale", "raw"):
        raise input_error(yaml_path, f"mode must be trinary, scale or raw, got {mode!r}")
    image_path = Path(image) if os.path.isabs(image) else yaml_path.parent / image
    grey, alpha = read_map_image(image_path)
    if mode == "raw":
        occupancy = np.clip(np.rint(255.0 * grey), -1, 127).astype(np.int8)
    else:
        p = grey if negate else 1.0 - grey
        occupancy = np.full(grey.shape, -1, np.int8)
        occupancy[p > occupied] = 100
        occupancy[p < free] = 0
        if mode == "scale":
            mid = (p >= free) & (p <= occupied) & (alpha >= 1.0 if alpha is not None else True)
            occupancy[mid] = np.rint(99.0 * (p[mid] - free) / (occupied - free)).astype(np.int8)
    return np.ascontiguousarray(occupancy[::-1]), resolution, (origin[0], origin[1], origin[2])


# Pixels an image may declare per byte of its file: a raw raster (PGM, PPM, BMP) holds at least a
# byte per pixel; deflate (PNG) packs at most 1032 bytes into one, so no real image declares more.
_PIXELS_PER_BYTE = {"PPM": 1.0}
_PIXELS_PER_BYTE_COMPRESSED = 1032.0


def read_map_image(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray | None]:
    """Read a map image (PGM, PNG, ... through Pillow) as map_server sees its pixels.

    Returns:
        ``(grey, alpha)``: grey value in [0, 1] (float64, (height, width), the file's top row
        first; a colour image's channels averaged), and alpha in [0, 1] (None without an alpha
        channel). Values are scaled by the image's maximum (a PGM's maxval, 255, 65535).

    Raises:
        MagslamError: The file cannot be read, is no image, is truncated, or declares more pixels
            than its bytes can hold.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
        with warnings.catch_warnings():
            # Pillow warns from 89 M pixels on; the cap below, from the file's size, is tighter
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            img = Image.open(path)
        with img:
            width, height = img.size
            cap = size * _PIXELS_PER_BYTE.get(img.format, _PIXELS_PER_BYTE_COMPRESSED)
            if width * height > cap:
                raise input_error(path, f"{img.format} image declares {width}x{height} pixels, more than "
                                        f"its {size} bytes can hold")
            if width == 0 or height == 0:
                raise input_error(path, f"image has width {width}, height {height}")
            img.load()
            grey, alpha = _image_values(img)
    except Image.DecompressionBombError:
        raise input_error(path, f"image declares more pixels than its {size} bytes can hold") from None
    except UnidentifiedImageError:
        raise input_error(path, "not an image that map_server reads (PGM, PNG, ...)") from None
    except OSError as exc:
        if isinstance(exc, FileNotFoundError) or exc.errno is not None:
            raise input_error(path, f"cannot read the map image ({exc.strerror or exc})") from None
        raise input_error(path, f"broken image ({exc})") from None
    except (ValueError, SyntaxError) as exc:
        raise input_error(path, f"broken image ({exc})") from None
    return grey, alpha


def _image_values(img: "Image.Image") -> tuple[np.ndarray, np.ndarray | None]:
    """Grey (mean of the colour channels) and alpha of a loaded image, both scaled to [0, 1]."""
    if img.mode in ("I", "I;16", "I;16B", "I;16L"):
        return np.asarray(img, dtype=np.float64) / 65535.0, None
    if img.mode == "F":
        raise ValueError("floating-point images are not map images")
    if img.mode not in ("1", "L", "LA", "RGB", "RGBA"):
        img = img.convert("RGBA" if "A" in img.getbands() or "transparency" in img.info else "RGB")
    values = np.asarray(img.convert("L") if img.mode == "1" else img, dtype=np.float64) / 255.0
    if values.ndim == 2:
        return values, None
    has_alpha = img.mode in ("LA", "RGBA")
    colour = values[..., :-1] if has_alpha else values
    return colour.mean(axis=2), (values[..., -1] if has_alpha else None)


def _num(value: float) -> str:
    return repr(float(value))


def _float(meta: dict, key: str, path: Path, default: float | None = None) -> float:
    value = meta.get(key, default)
    if not isinstance(value, float) or not math.isfinite(value):
        raise input_error(path, f"{key} must be a number, got {value!r}")
    return value


_NUMBER = re.compile(r"^[+-]?(\d+\.?\d*([eE][+-]?\d+)?|\.\d+([eE][+-]?\d+)?)$")


def _scalar(text: str):
    text = text.strip()
    if len(text) >= 2 and text[0] == text[-1] and text[0] in "'\"":
        return text[1:-1]
    if _NUMBER.match(text):
        return float(text)
    return text


def _parse_yaml(path: Path) -> dict:
    """The flat ``key: value`` subset of YAML that map_server files use (flow lists allowed)."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise input_error(path, f"cannot read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise input_error(path, "not a UTF-8 text file") from None
    meta: dict = {}
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.split(" #", 1)[0].strip() if not raw.lstrip().startswith("#") else ""
        if not line:
            continue
        key, sep, value = line.partition(":")
        key = key.strip()
        if not sep or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", key):
            raise input_error(path, f"expected 'key: value', got {raw.strip()[:40]!r}", line=number)
        value = value.strip()
        if value.startswith("["):
            if not value.endswith("]"):
                raise input_error(path, f"unterminated list for {key!r}", line=number)
            meta[key] = [_scalar(v) for v in value[1:-1].split(",") if v.strip()]
        else:
            meta[key] = _scalar(value)
    return meta
