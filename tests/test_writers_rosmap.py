"""ROS map_server PGM + YAML: writer output, round trip, y-flip, malformed input."""

from dataclasses import dataclass

import numpy as np
import pytest

from magslam_warp.errors import MagslamError
from magslam_warp.writers.rosmap import (logodds_to_trinary, read_map_image, read_ros_map,
                                         write_ros_map)


@dataclass(frozen=True)
class Grid:
    origin_x: float
    origin_y: float
    cell_size: float
    width: int
    height: int


def _logodds(seed=0, shape=(7, 11)):
    rng = np.random.default_rng(seed)
    l = rng.choice([-3.0, -0.5, 0.0, 0.4, 0.7, 3.0], size=shape)
    return l


def test_trinary_thresholds():
    # p = 0.65 <-> l = log(0.65/0.35) = 0.619; p = 0.196 <-> l = -1.411
    l = np.array([[0.0, 0.62, 0.618, -1.42, -1.40, np.nan]])
    assert logodds_to_trinary(l).tolist() == [[-1, 100, -1, 0, -1, -1]]


def test_pgm_pixels_and_yaml_text(tmp_path):
    l = np.zeros((2, 3))
    l[0, 0] = 5.0    # bottom-left occupied
    l[1, 2] = -5.0   # top-right free
    grid = Grid(-1.5, 2.25, 0.05, 3, 2)
    pgm, yaml = write_ros_map(tmp_path / "m", l, grid)
    data = pgm.read_bytes()
    assert data.startswith(b"P5\n")
    raster = data[-6:]
    # first PGM row is the top of the map (grid row 1)
    assert list(raster) == [205, 205, 254, 0, 205, 205]
    text = yaml.read_text()
    assert "image: m.pgm\n" in text
    assert "resolution: 0.05\n" in text
    assert "origin: [-1.5, 2.25, 0.0]\n" in text
    for line in ("negate: 0", "occupied_thresh: 0.65", "free_thresh: 0.196", "mode: trinary"):
        assert line + "\n" in text


def test_round_trip(tmp_path):
    l = _logodds(3, (13, 17))
    grid = Grid(3.0, -4.5, 0.1, 17, 13)
    _, yaml = write_ros_map(tmp_path / "sub" / "map.pgm", l, grid)
    occ, res, origin = read_ros_map(yaml)
    assert occ.dtype == np.int8 and occ.shape == (13, 17)
    np.testing.assert_array_equal(occ, logodds_to_trinary(l))
    assert res == 0.1 and origin == (3.0, -4.5, 0.0)
    assert not list((tmp_path / "sub").glob("*.tmp"))


def test_reads_p2_negate_and_scale(tmp_path):
    (tmp_path / "a.pgm").write_text("P2\n# c\n2 1\n255\n0 255\n")
    (tmp_path / "a.yaml").write_text("image: a.pgm\nresolution: 0.5\norigin: [0, 0, 0]\nnegate: 1\n"
                                     "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    occ, _, _ = read_ros_map(tmp_path / "a.yaml")
    assert occ.tolist() == [[0, 100]]   # negate: value 255 is occupied
    (tmp_path / "b.pgm").write_bytes(b"P5 1 1 255\n" + bytes([int(255 * 0.6)]))
    (tmp_path / "b.yaml").write_text("image: b.pgm\nresolution: 1\norigin: [0, 0, 0]\nmode: scale\n")
    occ, _, _ = read_ros_map(tmp_path / "b.yaml")
    p = 1 - int(255 * 0.6) / 255
    assert occ.tolist() == [[round(99 * (p - 0.196) / (0.65 - 0.196))]]


@pytest.mark.parametrize("pgm, needle", [
    (b"P6\n1 1\n255\n\x00", "broken image"),                 # a colour PPM, cut after one of 3 bytes
    (b"P5\n2 2\n255\n\x00\x00", "broken image"),
    (b"P5\n2 x\n255\n\x00\x00\x00\x00", "broken image"),
    (b"P5\n2", "broken image|not an image"),
    (b"P5\n0 2\n255\n", "not an image"),
    (b"P5\n40000 40000\n255\n\x00\x00", "declares more pixels than its 21 bytes can hold"),
    (b"GIF87a junk", "broken image|not an image"),
    (b"plain text", "not an image that map_server reads"),
])
def test_bad_pgm(tmp_path, pgm, needle):
    (tmp_path / "m.pgm").write_bytes(pgm)
    (tmp_path / "m.yaml").write_text("image: m.pgm\nresolution: 0.05\norigin: [0.0, 0.0, 0.0]\n")
    with pytest.raises(MagslamError, match=needle) as info:
        read_ros_map(tmp_path / "m.yaml")
    assert "m.pgm" in str(info.value)


@pytest.mark.parametrize("yaml, needle", [
    ("resolution: 0.05\norigin: [0, 0, 0]\n", "missing key 'image'"),
    ("image: m.pgm\nresolution: abc\norigin: [0, 0, 0]\n", "resolution must be a number"),
    ("image: m.pgm\nresolution: 0.05\norigin: [0, 0]\n", "origin must be a list of three"),
    ("image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0\n", "m.yaml:3: unterminated list"),
    ("image: m.pgm\njunk line\n", "m.yaml:2: expected 'key: value'"),
    ("image: m.pgm\nresolution: -1\norigin: [0, 0, 0]\n", "resolution must be > 0"),
    ("image: m.pgm\nresolution: 1\norigin: [0, 0, 0]\nmode: fancy\n", "mode must be"),
])
def test_bad_yaml(tmp_path, yaml, needle):
    (tmp_path / "m.pgm").write_bytes(b"P5\n1 1\n255\n\x00")
    (tmp_path / "m.yaml").write_text(yaml)
    with pytest.raises(MagslamError, match=needle) as info:
        read_ros_map(tmp_path / "m.yaml")
    assert "m.yaml" in str(info.value)


def test_missing_image(tmp_path):
    (tmp_path / "m.yaml").write_text("image: nothere.pgm\nresolution: 1\norigin: [0, 0, 0]\n")
    with pytest.raises(MagslamError, match="nothere.pgm: cannot read"):
        read_ros_map(tmp_path / "m.yaml")


def test_read_pgm_16bit(tmp_path):
    (tmp_path / "w.pgm").write_bytes(b"P5\n2 1\n1000\n" + np.array([3, 1000], ">u2").tobytes())
    grey, alpha = read_map_image(tmp_path / "w.pgm")
    np.testing.assert_allclose(grey, [[3 / 1000, 1.0]], atol=1 / 65535) and alpha is None


def _png(path, array, mode):
    from PIL import Image

    Image.fromarray(np.asarray(array, np.uint8), mode=mode).save(path, format="PNG")


def test_png_maps_read_as_map_server_reads_them(tmp_path):
    """map_server takes PNG too: the written PGM's pixels as a PNG give the same map; colour is averaged."""
    l = _logodds(5, (9, 14))
    pgm, yaml = write_ros_map(tmp_path / "m", l, Grid(1.0, 2.0, 0.05, 14, 9))
    grey, _ = read_map_image(pgm)
    _png(tmp_path / "m.png", np.rint(grey * 255), "L")
    (tmp_path / "p.yaml").write_text(yaml.read_text().replace("image: m.pgm", "image: m.png"))
    occ, res, origin = read_ros_map(tmp_path / "p.yaml")
    np.testing.assert_array_equal(occ, logodds_to_trinary(l))
    assert res == 0.05 and origin == (1.0, 2.0, 0.0)
    # RGB: the mean of the channels (0, 0, 255) -> 85 is dark (p = 0.67, occupied); alpha in scale mode
    rgba = np.array([[[0, 0, 255, 255], [254, 254, 254, 255], [160, 160, 160, 255], [160, 160, 160, 100]]])
    _png(tmp_path / "c.png", rgba, "RGBA")
    (tmp_path / "c.yaml").write_text("image: c.png\nresolution: 1\norigin: [0, 0, 0]\nmode: scale\n")
    occ, _, _ = read_ros_map(tmp_path / "c.yaml")
    p = 1 - 160 / 255
    assert occ.tolist() == [[100, 0, round(99 * (p - 0.196) / (0.65 - 0.196)), -1]]   # transparent: unknown
    grey, alpha = read_map_image(tmp_path / "c.png")
    np.testing.assert_allclose(grey[0, :2], [85 / 255, 254 / 255]) and np.testing.assert_allclose(alpha[0, 3], 100 / 255)


def test_a_png_that_declares_a_huge_image_is_refused_without_allocating_it(tmp_path):
    """A few hundred bytes that declare 12000 x 12000 pixels: refused from the header, nothing decoded."""
    import struct
    import tracemalloc
    import zlib

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    png = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", 12000, 12000, 8, 0, 0, 0, 0))
           + chunk(b"IDAT", zlib.compress(b"\x00" * 1000)) + chunk(b"IEND", b""))
    (tmp_path / "big.png").write_bytes(png)
    tracemalloc.start()
    try:
        with pytest.raises(MagslamError, match=r"big.png: PNG image declares 12000x12000 pixels, more than"):
            read_map_image(tmp_path / "big.png")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 5_000_000          # the 144 MB raster was never allocated
