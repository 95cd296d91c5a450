"""The `eval` command: the filter's absolute trajectory error on recordings with reference poses."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Annotated, Optional

import typer

from magslam_warp.atomic import atomic_write_text
from magslam_warp.cli.common import (DEFAULT_MAP_DESIGN, MAP_HELP, PROPOSAL_HELP, SET_HELP, error_boundary,
                                     parse_config_overrides)
from magslam_warp.engine import FilterConfig
from magslam_warp.engine.config import design_config
from magslam_warp.errors import MagslamError
from magslam_warp.evaluation.accuracy import (AccuracyCase, csv_rows, evaluate_accuracy, markdown_table,
                                              to_json)
from magslam_warp.io import detect_format, load_recording, parse_reader_options
from magslam_warp.io.reference import find_reference, read_reference
from magslam_warp.warp_setup import quiet_warp
from magslam_warp.writers.tum import write_tum


def _seeds(text: str) -> list[int]:
    """``"3"`` -> [0, 1, 2]; ``"0,4,7"`` -> [0, 4, 7]."""
    try:
        if "," in text:
            seeds = [int(s) for s in text.split(",") if s.strip()]
        else:
            n = int(text)
            if not 1 <= n <= 1000:
                raise MagslamError(f"--seeds {n}: expected 1 .. 1000 seeds, or a comma-separated list")
            seeds = list(range(n))
    except ValueError:
        raise MagslamError(f"--seeds {text!r}: expected a count or a comma-separated list of seeds") from None
    if not seeds or len(set(seeds)) != len(seeds) or any(not 0 <= s < 2**31 for s in seeds):
        raise MagslamError(f"--seeds {text!r}: seeds must be distinct integers in [0, 2**31)")
    return seeds


def _name(path: Path) -> str:
    name = path.name
    for tail in (".gz",):
        if name.endswith(tail):
            name = name[: -len(tail)]
    name = name.rsplit(".", 1)[0]
    return name[: -len("_raw")] if name.endswith("_raw") else name


def _write_outputs(result, out: Path, table: str) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "accuracy.md", table)
    atomic_write_text(out / "accuracy.json", json.dumps(to_json(result), indent=2) + "\n")
    rows = csv_rows(result)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(out / "accuracy.csv", buf.getvalue())
    files = [out / "accuracy.md", out / "accuracy.json", out / "accuracy.csv"]
    for r in result.runs:
        path = out / f"{r.name}_{r.mode.replace('+', '-')}_seed{r.seed}.tum"
        write_tum(path, result.times[r.name], r.trajectory, comment=f"magslam-warp eval: {r.name} seed {r.seed} "
                                                                    f"mode {r.mode} (SLAM frame, not aligned)")
        files.append(path)
    return files


def register(app: typer.Typer) -> None:
    """Add the `eval` command to the app."""

    @app.command("eval")
    @error_boundary
    def eval_(
        logs: Annotated[list[Path], typer.Argument(help="Recordings (text, MCAP, CARMEN, .log.gz) with reference "
                                                        "poses: their own, or NAME_ref.txt / NAME_ref.tum beside "
                                                        "NAME_raw.log(.gz), or --reference.")],
        reference: Annotated[Optional[list[Path]], typer.Option(
            "--reference", help="Reference poses per recording, in the order of the recordings (repeatable): "
                                "'index timestamp x y theta' lines (by scan index) or TUM (by time).")] = None,
        seeds: Annotated[str, typer.Option(help="Seeds: a count N (0..N-1) or a comma-separated list.")] = "3",
        mode: Annotated[str, typer.Option(help="Filter mode: laser, laser+mag or mag.")] = "laser",
        map_design: Annotated[str, typer.Option("--map", help=MAP_HELP)] = DEFAULT_MAP_DESIGN,
        proposal: Annotated[Optional[str], typer.Option(help=PROPOSAL_HELP)] = None,
        particles: Annotated[Optional[int], typer.Option(help="Particles while mapping (default: the engine's).")] = None,
        device: Annotated[str, typer.Option(help="Engine device: auto, cpu, cuda:0, ...")] = "auto",
        steps: Annotated[Optional[int], typer.Option(help="Use only the first N scans of each recording.")] = None,
        out: Annotated[Path, typer.Option(help="Folder for accuracy.md, accuracy.json, accuracy.csv and the "
                                               "estimated trajectories (TUM).")] = Path("eval-out"),
        set_: Annotated[Optional[list[str]], typer.Option(
            "--set", help=SET_HELP)] = None,
        option: Annotated[Optional[list[str]], typer.Option(
            "--option", "-o", help="Reader option KEY=VALUE, repeatable (as for `info`).")] = None,
        isolate: Annotated[bool, typer.Option(help="Run each seed in a fresh process, so its peak memory is "
                                                   "its own.")] = True,
    ) -> None:
        """Absolute trajectory error (SE(2)-aligned over the whole run: RMSE, median, max) of the filter
        over N seeds on each recording, beside raw odometry's, with each run's wall time and peak memory;
        prints a Markdown table and writes it (Markdown, JSON, CSV) to --out."""
        quiet_warp()
        changes = parse_config_overrides(set_ or [])
        if particles is not None:
            changes["particle_count"] = particles
            changes.setdefault("hijack_particle_count", max(particles, FilterConfig.hijack_particle_count))
        config = design_config(map_design, proposal).replace(**changes)
        seed_list = _seeds(seeds)
        if reference and len(reference) != len(logs):
            raise MagslamError(f"--reference given {len(reference)} times for {len(logs)} recordings; give one "
                               "per recording, in order, or none")
        if steps is not None and steps < 2:
            raise MagslamError(f"--steps {steps}: expected at least 2")
        cases = []
        for k, log in enumerate(logs):
            fmt = detect_format(log)
            rec = load_recording(log, format=fmt, **parse_reader_options(fmt, option or []))
            ref_path = reference[k] if reference else find_reference(log)
            name = _name(log)
            if ref_path is not None:
                ref = read_reference(ref_path, rec)
                pose, assoc = ref.pose, f"{ref.association}: {Path(ref.source).name}"
            elif rec.pose is not None:
                pose, assoc = rec.pose.astype(float), f"the recording's {rec.pose_kind.replace('_', ' ')} poses"
            else:
                raise MagslamError(f"{log}: no reference poses (none in the file, no {name}_ref.txt or "
                                   f"{name}_ref.tum beside it); give --reference FILE")
            if steps is not None and steps < rec.step_count:
                rec, pose = rec.slice(0, steps), pose[:steps]
            if any(c.name == name for c in cases):
                name = f"{name}-{k}"
            cases.append(AccuracyCase(name, rec, pose, assoc, source=str(log)))

        def progress(run):
            typer.echo(f"eval: {run.name} seed {run.seed}: ATE {run.ate.rmse_m:.3f} m in {run.wall_s:.1f} s, "
                       f"peak {run.peak_rss_mb:.0f} MB", err=True)

        result = evaluate_accuracy(cases, config, seed_list, mode=mode, device=device, isolate=isolate,
                                   progress=progress)
        table = markdown_table(result)
        files = _write_outputs(result, out, table)
        typer.echo(table)
        typer.echo(f"wrote {len(files)} files to {out}")
