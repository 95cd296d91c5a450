"""Plot throughput against the number of runs from a `bench step` table in a Markdown file.

Usage: ``python benchmarks/plot_step_curve.py BENCH.md OUT.png [--title TEXT]``. Reads every row of
the first "Filter step" table (graph on), draws particle-beam evaluations/s and run-steps/s
against runs, one line per particle count, log-log.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def read_step_rows(path: str | Path) -> list[dict]:
    rows, header, inside = [], None, False
    for line in Path(path).read_text().splitlines():
        if line.startswith("## "):
            if inside and rows:
                break
            inside = line.strip() == "## Filter step"
            header = None
            continue
        if not inside or not line.startswith("|"):
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if header is None:
            header = cells
        elif not set(cells[0]) <= set("- "):
            rows.append(dict(zip(header, cells)))
    return rows


def main(argv: list[str] | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from magslam_warp.atomic import atomic_savefig

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("markdown")
    p.add_argument("out")
    p.add_argument("--title", default="")
    args = p.parse_args(argv)
    rows = [r for r in read_step_rows(args.markdown) if r.get("graph", "on") == "on"]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for particles in sorted({int(r["particles"]) for r in rows}):
        sel = sorted((r for r in rows if int(r["particles"]) == particles), key=lambda r: int(r["runs"]))
        runs = [int(r["runs"]) for r in sel]
        axes[0].plot(runs, [float(r["beam evals/s"]) for r in sel], "o-", label=f"{particles} particles")
        axes[1].plot(runs, [float(r["run-steps/s"]) for r in sel], "o-", label=f"{particles} particles")
    for ax, label in zip(axes, ("particle-beam evaluations / s", "run-steps / s")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("runs in the batch")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    if args.title:
        fig.suptitle(args.title, fontsize=10)
    fig.tight_layout()
    atomic_savefig(fig, args.out, dpi=120)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
