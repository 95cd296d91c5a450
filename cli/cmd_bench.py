"""The `bench` commands: ray casting, the filter step and the sweep, timed on a device.

They run the scripts in the source checkout's ``benchmarks/`` folder (the CLI installs them
nowhere else; an installed package without that folder says so). Each prints a table, and
``--append FILE`` adds it to a Markdown file (BENCHMARKS.md) with the device name, the Warp
version and the date, atomically.
"""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

from magslam_warp.cli.common import error_boundary
from magslam_warp.errors import MagslamError
from magslam_warp.warp_setup import quiet_warp

bench_app = typer.Typer(help="Benchmarks: ray casting, the filter step, the sweep.", no_args_is_help=True)


def benchmarks_dir() -> Path:
    """The ``benchmarks/`` folder: ``$MAGSLAM_BENCHMARKS`` or the one beside ``cli/`` in a checkout."""
    env = os.environ.get("MAGSLAM_BENCHMARKS")
    folder = Path(env) if env else Path(__file__).resolve().parents[1] / "benchmarks"
    if not (folder / "bench_raycast.py").is_file():
        raise MagslamError(f"{folder}: no benchmark scripts here; run from a source checkout (pip install -e .) "
                           f"or set MAGSLAM_BENCHMARKS to its benchmarks/ folder")
    return folder


def load_bench(name: str):
    """Import ``benchmarks/<name>.py`` as a module."""
    path = benchmarks_dir() / f"{name}.py"
    key = f"magslam_benchmarks_{name}"
    if key in sys.modules:
        return sys.modules[key]
    spec = importlib.util.spec_from_file_location(key, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[key] = module
    spec.loader.exec_module(module)
    return module



@bench_app.command("raycast")
def raycast(
    image: Annotated[Optional[Path], typer.Argument(help="Occupancy image, PNG or PGM, dark = occupied "
                                                         "(default: benchmarks/maps/floor-5cm.png).")] = None,
    resolution: Annotated[float, typer.Option(help="Cell size [m].")] = 0.05,
    rays: Annotated[Optional[int], typer.Option(help="Random free-space queries per launch "
                                                     "(default 2^24 on CUDA, 2^18 on the CPU).")] = None,
    max_range: Annotated[float, typer.Option(help="Maximum range [cells].")] = 500.0,
    device: Annotated[str, typer.Option(help="auto, cpu or cuda:N.")] = "auto",
    methods: Annotated[str, typer.Option(help="Comma-separated: dda, march, march-exit, march-exit-tiled, two-level, "
                                          "persistent, interleave4, march-quad, persistent-quad.")]
    = "dda,march,march-exit,march-exit-tiled,two-level,persistent,interleave4,march-quad,persistent-quad",
    repeats: Annotated[Optional[int], typer.Option(help="Timed launches per method (median).")] = None,
    sample: Annotated[int, typer.Option(help="Rays checked against the NumPy exact traversal.")] = 4096,
    seed: Annotated[int, typer.Option(help="Seed of the queries.")] = 0,
    block_dim: Annotated[int, typer.Option(help="CUDA threads per block.")] = 256,
    threshold: Annotated[float, typer.Option(help="Pixels darker than this fraction of white are occupied.")] = 0.5,
    transfer_rays: Annotated[int, typer.Option(help="Queries of the timing with host transfers (0: skip).")]
    = 200_000,
    append: Annotated[Optional[Path], typer.Option(help="Append the table to this Markdown file.")] = None,
) -> None:
    """Rays/s of the ray-casting kernels on a map, with their agreement with exact traversal."""
    _raycast(image, resolution, rays, max_range, device, methods, repeats, sample, seed, block_dim, threshold,
             transfer_rays, append)


@error_boundary
def _raycast(image, resolution, rays, max_range, device, methods, repeats, sample, seed, block_dim, threshold,
             transfer_rays, append) -> None:
    quiet_warp()
    mod = load_bench("bench_raycast")
    res = mod.run_raycast(image if image is not None else mod.DEFAULT_MAP, resolution=resolution, rays=rays,
                          max_range_cells=max_range, device=device, repeats=repeats, sample=sample, seed=seed,
                          methods=tuple(m.strip() for m in methods.split(",") if m.strip()), block_dim=block_dim,
                          threshold=threshold, transfer_rays=transfer_rays)
    typer.echo(res.summary())
    typer.echo(res.table())
    for row in res.rows:
        typer.echo(f"agreement {row.method}: {100 * row.exact:.2f}% exact, {100 * row.within_one:.2f}% within one "
                   f"cell of the exact traversal ({res.sample} rays)")
    if append is not None:
        load_bench("bench_common").append_markdown(append, "Ray casting", res.device, res.table(), res.summary())
        typer.echo(f"appended to {append}")


@bench_app.command("step")
def step(
    recording: Annotated[Optional[Path], typer.Argument(help="Recording (default datasets/hallway-elevator.txt).")]
    = None,
    device: Annotated[str, typer.Option(help="auto, cpu or cuda:N.")] = "auto",
    sizes: Annotated[Optional[str], typer.Option(help="RUNSxPARTICLES,... (default: 1x100 up to thousands of runs "
                                                      "on CUDA, small ones on the CPU).")] = None,
    entries: Annotated[int, typer.Option(help="Timed schedule entries per size.")] = 30,
    warmup: Annotated[int, typer.Option(help="Entries stepped before timing.")] = 10,
    start: Annotated[int, typer.Option(help="First recording step of the runs.")] = 200,
    profile: Annotated[bool, typer.Option("--profile/--no-profile", help="Each kernel's share of the time.")] = True,
    graph_compare: Annotated[bool, typer.Option("--graph-compare/--no-graph-compare",
                                                help="On CUDA, also time small batches without CUDA graphs.")] = True,
    append: Annotated[Optional[Path], typer.Option(help="Append the table to this Markdown file.")] = None,
) -> None:
    """Filter steps/s and particle-beam evaluations/s of the full engine step, per batch size."""
    _step(recording, device, sizes, entries, warmup, start, profile, graph_compare, append)


@error_boundary
def _step(recording, device, sizes, entries, warmup, start, profile, graph_compare, append) -> None:
    quiet_warp()
    mod = load_bench("bench_step")
    res = mod.run_step(recording if recording is not None else mod.DEFAULT_RECORDING, device=device,
                       sizes=mod.parse_sizes(sizes) if sizes else None, entries=entries, warmup=warmup, start=start,
                       profile=profile, graph_compare=graph_compare)
    typer.echo(res.summary())
    typer.echo(res.table())
    if append is not None:
        load_bench("bench_common").append_markdown(append, "Filter step", res.device, res.table(), res.summary())
        typer.echo(f"appended to {append}")


@bench_app.command("sweep")
def sweep(
    datasets: Annotated[Optional[Path], typer.Argument(help="Recordings folder (default datasets/).")] = None,
    device: Annotated[str, typer.Option(help="auto, cpu or cuda:N.")] = "auto",
    jobs: Annotated[str, typer.Option(help="Comma-separated: main (README main job), sweep (--seeds N).")]
    = "main,sweep",
    main_seeds: Annotated[int, typer.Option(help="Seeds of the main job (the README main job: 2).")] = 2,
    seeds: Annotated[int, typer.Option(help="Seeds of the sweep job.")] = 100,
    extra: Annotated[str, typer.Option(help="More sweep arguments for both jobs, e.g. '--executor local'.")] = "",
    out_dir: Annotated[Optional[Path], typer.Option(help="Where the results stores go (default: a temp folder).")]
    = None,
    append: Annotated[Optional[Path], typer.Option(help="Append the table to this Markdown file.")] = None,
) -> None:
    """End-to-end wall time of the README main job and of a 100-seed sweep over datasets/."""
    _sweep(datasets, device, jobs, main_seeds, seeds, extra, out_dir, append)


@error_boundary
def _sweep(datasets, device, jobs, main_seeds, seeds, extra, out_dir, append) -> None:
    mod = load_bench("bench_sweep")
    res = mod.run_sweep_bench(datasets if datasets is not None else mod.DEFAULT_DATASETS, device=device,
                              jobs=tuple(j.strip() for j in jobs.split(",") if j.strip()), main_seeds=main_seeds,
                              seeds=seeds, extra=extra, out_dir=out_dir)
    typer.echo(res.table())
    for row in res.rows:
        if row.exit_code:
            typer.echo(f"{row.job} exited with {row.exit_code}: {row.tail}", err=True)
    if append is not None:
        load_bench("bench_common").append_markdown(append, "Sweep wall time", res.device, res.table())
        typer.echo(f"appended to {append}")


def register(app: typer.Typer) -> None:
    """Add the `bench` command group to the app."""
    app.add_typer(bench_app, name="bench")
