"""The `localize` and `magmap` commands: localization on a saved map, and a magnetic map from poses."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import numpy as np
import typer

from magslam_warp.atomic import atomic_write_text
from magslam_warp.cli.common import error_boundary
from magslam_warp.engine import FilterConfig
from magslam_warp.errors import MagslamError
from magslam_warp.io import load_recording
from magslam_warp.io.magmap import magnetic_map_from_samples, write_magnetic_map
from magslam_warp.modes import check_mode
from magslam_warp.run.localization import load_maps, localize as run_localization
from magslam_warp.writers.tum import write_tum


def _start(text: str | None):
    if text is None:
        return None
    try:
        values = tuple(float(t) for t in text.split(","))
    except ValueError:
        raise MagslamError(f"localize: --start must be x,y,yaw (numbers), got {text!r}") from None
    if len(values) != 3:
        raise MagslamError(f"localize: --start must be x,y,yaw, got {text!r}")
    return values


@error_boundary
def localize(
    recording: Annotated[Path, typer.Argument(help="Recording to localize (any format, or a magnetic CSV "
                                                   "S-mag.csv).")],
    map_yaml: Annotated[Optional[Path], typer.Option("--map", help="Occupancy map: ROS map_server YAML (+ its "
                                                                  "PGM), e.g. a run's map_<mode>.yaml.")] = None,
    mag_map: Annotated[Optional[Path], typer.Option(help="Magnetic map (.npz, see docs/FORMATS.md), e.g. from "
                                                         "`magslam-warp magmap`.")] = None,
    mode: Annotated[str, typer.Option(help="Weighting: mag, laser or laser+mag.")] = "laser+mag",
    start: Annotated[Optional[str], typer.Option(help="Known start pose x,y,yaw in the map frame [m, m, rad]; "
                                                      "default: uniform over the mapped free space (global).")] = None,
    seeds: Annotated[int, typer.Option(help="Runs (seeds 0..N-1), one batch.")] = 1,
    particles: Annotated[Optional[int], typer.Option(help="Particles per run (default: the engine's).")] = None,
    hijack_particles: Annotated[Optional[int], typer.Option(help="Particles of the uniform start (default: the "
                                                                 "engine's).")] = None,
    mag_sigma: Annotated[Optional[float], typer.Option(help="Magnetic likelihood sigma [sensor units] (default: "
                                                            "the engine's).")] = None,
    device: Annotated[str, typer.Option(help="Engine device: auto, cpu or cuda:N.")] = "auto",
    out: Annotated[Path, typer.Option(help="Output folder: trajectories (TUM) and summary.json.")] = Path("localize-out"),
) -> None:
    """Localize on a saved map (map fixed, no mapping), with the magnetic and/or the laser term."""

    check_mode(mode)
    if seeds < 1:
        raise MagslamError(f"localize: --seeds must be >= 1, got {seeds}")
    changes = {"particle_count": particles, "hijack_particle_count": hijack_particles, "mag_sigma": mag_sigma}
    base = FilterConfig()
    changes = {k: v for k, v in changes.items() if v is not None}
    if "particle_count" in changes and "hijack_particle_count" not in changes:
        changes["hijack_particle_count"] = max(changes["particle_count"], base.hijack_particle_count)
    config = base.replace(**changes)
    rec = load_recording(recording)
    maps, config = load_maps(config, occupancy_yaml=map_yaml, mag_map=mag_map, start=_start(start))
    result = run_localization(rec, maps, config, seeds=range(seeds), mode=mode, device=device)
    out.mkdir(parents=True, exist_ok=True)
    summary = {"recording": str(recording), "mode": mode, "map": None if map_yaml is None else str(map_yaml),
               "mag_map": None if mag_map is None else str(mag_map), "start": start, "runs": []}
    for k in range(seeds):
        write_tum(out / f"trajectory_s{k}.tum", rec.time[result.steps[k]], result.trajectories[k])
        err = result.position_error_m[k]
        summary["runs"].append({
            "seed": k, "final_pose": [float(v) for v in result.trajectories[k, -1]],
            "median_error_m": None if not np.isfinite(err).any() else float(np.nanmedian(err)),
            "final_error_m": None if not np.isfinite(err[-1]) else float(err[-1])})
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=1) + "\n")
    errs = [r["median_error_m"] for r in summary["runs"] if r["median_error_m"] is not None]
    typer.echo(f"localized {seeds} run(s) of {recording} on the saved map ({mode}); output in {out}"
               + (f"; median position error {np.median(errs):.2f} m against the reference" if errs else ""))


@error_boundary
def magmap(
    recording: Annotated[Path, typer.Argument(help="Recording with reference poses and a magnetometer.")],
    out: Annotated[Path, typer.Argument(help="Magnetic map to write (.npz).")],
    cell_size: Annotated[float, typer.Option(help="Cell size [m].")] = 0.2,
) -> None:
    """Build a magnetic map (mean planar magnitude per cell) from a recording's reference poses."""

    rec = load_recording(recording)
    if rec.pose is None:
        raise MagslamError(f"{recording}: no reference poses to place the magnetometer samples at")
    if not rec.has_mag:
        raise MagslamError(f"{recording}: no magnetometer")
    m = magnetic_map_from_samples(rec.pose[:, :2], rec.mag_planar, cell_size,
                                  unit=rec.metadata.get("mag_unit", "sensor units"))
    write_magnetic_map(out, m)
    typer.echo(f"wrote {out}: {m.width} x {m.height} cells of {m.cell_size:g} m, "
               f"{int((m.count > 0).sum())} with samples")


def register(app: typer.Typer) -> None:
    """Add the `localize` and `magmap` commands to the app."""
    app.command("localize")(localize)
    app.command("magmap")(magmap)
