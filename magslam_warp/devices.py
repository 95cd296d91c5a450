"""Device names: what ``--device`` means on this machine (one place for the engine, sweep and CLI).

``auto`` is CUDA device 0 when Warp sees a GPU, else the CPU; ``cpu`` and ``cuda:N`` name one
device; a sweep's ``--device`` may also list GPUs (``cuda:0,cuda:1``), one worker each. The
*device class* (``cuda`` or ``cpu``) is what records depend on: they are equal on every device
of a class but not across classes (float rounding differs between the CPU and CUDA builds of the
kernels), so it is what a resumed sweep compares.
"""

from __future__ import annotations

import os

import warp as wp

from magslam_warp.errors import MagslamError
from magslam_warp.warp_setup import init_warp


def resolve_device(name: str = "auto") -> str:
    """A Warp device name for ``"auto"`` (CUDA when present, else CPU), ``"cpu"`` or ``"cuda:N"``."""
    init_warp()
    if name == "auto":
        return "cuda:0" if wp.get_cuda_device_count() > 0 else "cpu"
    if name == "cpu":
        return "cpu"
    if name == "cuda":
        name = "cuda:0"
    if name.startswith("cuda:") and name[5:].isdigit():
        count = wp.get_cuda_device_count()
        if int(name[5:]) >= count:
            raise MagslamError(f"device {name!r}: this machine has {count} CUDA device(s)")
        return name
    raise MagslamError(f"unknown device {name!r}; use auto, cpu or cuda:N")


def parse_devices(text: str) -> list[str]:
    """``"cuda:0,cuda:1"`` -> ``["cuda:0", "cuda:1"]`` (a single name gives one entry).

    Raises:
        MagslamError: an empty entry, a repeated one, or a list that mixes ``auto``/``cpu`` with GPUs.
    """
    names = [n.strip() for n in str(text).split(",")]
    if any(not n for n in names) or len(set(names)) != len(names):
        raise MagslamError(f"--device {text!r}: expected auto, cpu, cuda:N or a list cuda:0,cuda:1")
    if len(names) > 1 and not all(n.startswith("cuda:") and n[5:].isdigit() for n in names):
        raise MagslamError(f"--device {text!r}: a device list names CUDA devices only (cuda:0,cuda:1)")
    return names


def cuda_device_count() -> int:
    """CUDA devices Warp sees in this process (0 without Warp or CUDA)."""
    try:
        init_warp()
        return int(wp.get_cuda_device_count())
    except Exception:                                 # no driver: a CPU machine
        return 0


def device_class(device: str) -> str:
    """``"cuda"`` or ``"cpu"``: the kind of device that ``device`` runs the engine on here.

    Records are equal on every device of one class (any GPU, any number of workers) but not across
    classes (float rounding differs between the CPU and CUDA builds of the kernels), so the class
    is what ``--resume`` compares.
    """
    names = parse_devices(device)
    if names == ["auto"]:
        return "cuda" if cuda_device_count() else "cpu"
    return "cuda" if names[0].startswith("cuda") else "cpu"


def device_name(requested: str) -> str:
    """Name of the device the engine will use for ``requested`` (best effort, for config.json)."""
    try:
        dev = resolve_device(requested)
    except MagslamError:                              # a device list or a device this machine lacks
        dev = requested
    try:
        d = wp.get_device(None if str(dev) == "auto" else str(dev))
        return f"{d.alias} ({d.name})"
    except Exception:
        return str(dev)


FALLBACK_HOST_BYTES = 8 * 1024**3
"""Available host memory assumed where the system does not say [bytes]."""


def available_host_memory() -> int:
    """Host memory available to new allocations now [bytes]: ``MemAvailable`` of /proc/meminfo,
    else free pages times the page size, else :data:`FALLBACK_HOST_BYTES`."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return FALLBACK_HOST_BYTES
