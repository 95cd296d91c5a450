"""Shared pieces of the benchmark scripts: tables, the BENCHMARKS.md appendix, device names."""

from __future__ import annotations

import datetime as _dt
import os
import platform
from pathlib import Path


def format_table(header: list[str], rows: list[list]) -> str:
    """A Markdown table (numbers already formatted as strings or formatted with ``str``)."""
    cells = [[str(c) for c in row] for row in rows]
    widths = [max(len(h), *(len(r[i]) for r in cells)) if cells else len(h) for i, h in enumerate(header)]
    line = "| " + " | ".join(h.ljust(w) for h, w in zip(header, widths)) + " |"
    rule = "| " + " | ".join("-" * w for w in widths) + " |"
    body = ["| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |" for r in cells]
    return "\n".join([line, rule, *body])


def device_name(device: str) -> str:
    """A human name of a Warp device: the GPU's name, or the CPU model with 'one Warp thread'."""
    import warp as wp

    d = wp.get_device(device)
    if d.is_cuda:
        return f"{d.name} ({device})"
    return f"CPU {cpu_model()}, one Warp thread ({os.cpu_count()} cores)"


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo, else what ``platform`` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def stamp(device: str) -> str:
    """`device, Warp version, UTC date` line that heads every appended table."""
    import warp as wp

    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    return f"device: {device_name(device)}; Warp {wp.__version__}; {now}"


def append_markdown(path: str | os.PathLike, title: str, device: str, table: str, notes: str = "") -> None:
    """Append ``## title`` with the device stamp, the table and notes to ``path`` (atomic rewrite)."""
    from magslam_warp.atomic import atomic_write_text

    target = Path(path)
    old = target.read_text(encoding="utf-8") if target.exists() else "# Benchmarks\n"
    block = f"\n## {title}\n\n{stamp(device)}\n\n{table}\n"
    if notes:
        block += f"\n{notes.strip()}\n"
    atomic_write_text(target, old.rstrip("\n") + "\n" + block)


def injected_specs(step_count: int, seeds, steps, gap: int, mode: str):
    """Per seed a parent run and, per reappearance step, a fork of it hijacked ``gap`` steps before
    (:func:`magslam_warp.sweep.plan.injected_fork`), as the probe scripts run them.

    Returns:
        The RunSpecs (each parent before its forks) and per fork (its index, its parent's index,
        its entry, the reappearance step).
    """
    import numpy as np

    from magslam_warp.engine import RunSpec
    from magslam_warp.sweep.plan import injected_fork

    specs, forks = [], []
    for seed in seeds:
        parent = len(specs)
        specs.append(RunSpec(seed=seed, mode=mode))
        for step in steps:
            h = step - gap
            schedule, flags = injected_fork(np.arange(step_count), h, gap)
            forks.append((len(specs), parent, h, step))
            specs.append(RunSpec(seed=seed, mode=mode, schedule=schedule, hijack=flags, fork_of=parent, fork_at=h))
    return specs, forks
