"""A sweep with FilterConfig fields set (``magslam-warp sweep --set FIELD=VALUE`` does the same; kept because
BENCHMARKS.md and NOTES.md name it for the relocalisation numbers measured before the flag existed).

Usage::

    python benchmarks/sweep_with.py datasets/hallway-elevator.txt --seeds 10 --hijacks marked \\
        --set reloc_mag_temperature_scale=4 --out /tmp/he-t4

Prints laser / laser+mag loop closures per recording (the sweep's verdict); the store in ``--out`` is a
normal sweep store (``magslam-warp report`` reads it).
"""

from __future__ import annotations

import argparse

from magslam_warp.cli.common import parse_config_overrides
from magslam_warp.engine import FilterConfig
from magslam_warp.errors import MagslamError
from magslam_warp.sweep import SweepConfig, run_sweep
from magslam_warp.warp_setup import init_warp


def _overrides(pairs: list[str]) -> dict:
    try:
        return parse_config_overrides(pairs)
    except MagslamError as exc:
        raise SystemExit(str(exc)) from None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("paths", nargs="+")
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--hijacks", default="auto", help="'marked', 'auto' or a count")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE")
    ap.add_argument("--device", default="auto")
    ap.add_argument("--out", default="sweep-out")
    args = ap.parse_args()
    init_warp()
    hijacks = int(args.hijacks) if args.hijacks.isdigit() else args.hijacks
    config = SweepConfig(seeds=tuple(range(args.seeds)), hijacks=hijacks, device=args.device, out_dir=args.out,
                         filter=FilterConfig().replace(**_overrides(args.set)))
    for row in run_sweep(config, args.paths).summary():
        print(f"{row.recording} {row.mode}: {row.closed}/{row.evaluated} loop closed")


if __name__ == "__main__":
    main()
