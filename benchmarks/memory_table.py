"""Device bytes per run of each recording and map design, and the runs that fit a card.

For every recording and design: the engine's own count of its arrays for one run
(``magslam_warp.engine.bytes_per_run(recording, design_config(design))``: 3000 hijack particle
slots, 0.1 m cells, the reader's drift-bounded grid; a recording without a magnetometer gets a
one-cell magnetic grid), the same per particle (per mapping particle: 30 in the particle design,
200 in the paper's), and how many runs fit one ``run_batch`` chunk (``--fraction`` of the card,
``engine.batch.CUDA_FREE_FRACTION`` by default) and the whole card of ``--card-gb`` GB.

Run as ``python benchmarks/memory_table.py RECORDING...`` (a Markdown table on stdout).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def rows(paths: list[str], card_gb: float, fraction: float) -> list[tuple]:
    """One table row per (recording, design)."""
    from magslam_warp.engine import bytes_per_run
    from magslam_warp.engine.config import design_config
    from magslam_warp.engine.engine import storage_grids
    from magslam_warp.io import load_recording

    card = card_gb * 1e9
    out = []
    for path in paths:
        recording = load_recording(Path(path))
        name = Path(path).name.split("_raw")[0]
        for design in ("shared", "particle"):
            config = design_config(design)
            grid, mag = storage_grids(recording, config)
            per_run = bytes_per_run(recording, config)
            size = f"{grid.width} x {grid.height}" + (f" (mag {mag.width} x {mag.height})" if mag.cells > 1 else "")
            out.append((name, size, design, config.maps_per_run, f"{per_run / 1e6:.1f} MB",
                        f"{per_run / config.particle_count / 1e6:.2f} MB ({config.particle_count})",
                        int(card * fraction // per_run), int(card // per_run)))
    return out


def main(argv: list[str] | None = None) -> None:
    from magslam_warp.engine.batch import CUDA_FREE_FRACTION

    p = argparse.ArgumentParser(description="Device bytes per run and the runs that fit a card.")
    p.add_argument("recordings", nargs="+")
    p.add_argument("--card-gb", type=float, default=80.0)
    p.add_argument("--fraction", type=float, default=CUDA_FREE_FRACTION)
    a = p.parse_args(argv)
    head = ("recording", "grid", "design", "maps per run", "bytes per run", "per particle",
            f"runs per chunk ({100 * a.fraction:.0f} % of {a.card_gb:g} GB)", f"runs per {a.card_gb:g} GB")
    print("| " + " | ".join(head) + " |")
    print("| " + " | ".join("---" for _ in head) + " |")
    for r in rows(a.recordings, a.card_gb, a.fraction):
        print("| " + " | ".join(str(c) for c in r) + " |")


if __name__ == "__main__":
    sys.exit(main())
