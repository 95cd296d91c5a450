"""Checks of an untrusted ``.npz`` before ``np.load`` reads it.

NumPy allocates a ``.npy`` member's declared shape before it reads the member's data: a 2 KB file
declaring 200000 x 200000 float32 asked for 149 GiB (MemoryError, or memory overcommitted)
instead of naming the file. So every member's declared bytes are checked against the bytes the
member holds, and a deflated member's declared size against what deflate can give from its
compressed bytes, before anything is loaded.
"""

from __future__ import annotations

import math
import os
import zipfile

from numpy.lib import format as npformat

from magslam_warp.errors import MagslamError

DEFLATE_MAX_RATIO = 1032
"""Most bytes deflate inflates from one compressed byte (zlib's technical limit, about 1032:1)."""


def check_npy_member(path: str | os.PathLike, zf: zipfile.ZipFile, info: zipfile.ZipInfo) -> None:
    """A ``.npy`` member's header must not declare more data than the member holds.

    Raises:
        MagslamError: ``<file>: member <name> ...`` for a member of an unknown ``.npy`` version or
            one whose declared shape needs more bytes than it holds.
    """
    if not info.filename.endswith(".npy"):
        return
    with zf.open(info) as fh:
        version = npformat.read_magic(fh)
        if version not in ((1, 0), (2, 0)):
            raise MagslamError(f"{os.fspath(path)}: member {info.filename} is a .npy of version {version}; "
                               "1.0 or 2.0 is read")
        read_header = npformat.read_array_header_1_0 if version == (1, 0) else npformat.read_array_header_2_0
        shape, _, dtype = read_header(fh)
        need = math.prod(shape) * dtype.itemsize
        have = info.file_size - fh.tell()
    if need > have:
        raise MagslamError(f"{os.fspath(path)}: member {info.filename} declares shape {shape} ({need} bytes) but "
                           f"holds {have} bytes")


def check_npz(path: str | os.PathLike) -> None:
    """Every member of the ``.npz`` at ``path``: stored or deflated, its declared size within what its
    compressed bytes can give, its declared shape within its size (:func:`check_npy_member`).

    Raises:
        MagslamError: ``<file>: ...`` as above, or for a file that is not a zip.
        OSError: Where the file cannot be read.
    """
    try:
        with zipfile.ZipFile(path) as zf:
            for info in zf.infolist():
                limit = {zipfile.ZIP_STORED: info.compress_size,
                         zipfile.ZIP_DEFLATED: DEFLATE_MAX_RATIO * info.compress_size + 1024}.get(info.compress_type)
                if limit is None or info.file_size > limit:
                    raise MagslamError(f"{os.fspath(path)}: member {info.filename} declares {info.file_size} bytes "
                                       f"from {info.compress_size} (compression {info.compress_type}); an .npz is "
                                       "stored or deflated")
                check_npy_member(path, zf, info)
    except (zipfile.BadZipFile, EOFError, ValueError) as exc:
        raise MagslamError(f"{os.fspath(path)}: not an .npz: {exc}") from None
