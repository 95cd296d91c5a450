"""The particle design on the shared CARMEN logs as other sensors, scan rates and odometry would see them.

The four shared logs all come from SICK-style lasers (180 beams, 1 deg, long range) scanning about
every 0.1-5 s on robots with good odometry. A constant that silently assumes that sensor fails on a
log from another one. This script derives, from each ``NAME_raw.log.gz`` and its ``NAME_ref.txt``,
a variant log as another sensor would have recorded the same building, writes it as a CARMEN log,
reads it back with the package's own reader (the same path as ``magslam-warp eval``), and runs the
particle design (``--map particle``, engine defaults) over a few seeds beside the variant's own
raw-odometry ATE.

Variants (each a text transform of the log's FLASER lines, so the ODOM stream, its stamps and the
reader's odometry-gap detection stay as they are; ``odom2x`` is applied to the read recording):

* ``range5.6`` / ``range10``: a Hokuyo URG-04LX (5.6 m) or a 10 m laser: every reading at or
  beyond the range reads as the sensor's maximum, declared by PARAM ``robot_front_laser_max``.
* ``beams/2`` / ``beams/4``: every 2nd / 4th beam (2 deg / 4 deg resolution), geometry in PARAMs
  ``laser_front_laser_fov`` and ``laser_front_laser_resolution``.
* ``fov120``: only the middle 120 deg of the scan.
* ``rate/2``: every 2nd scan dropped (half the scan rate; the odometry keeps every ODOM message).
* ``dropout5``: 5 % of the readings (uniform, seeded) read 0, a no-echo dropout.
* ``odom2x``: the odometry's per-step error doubled: each step's increment gets Gaussian noise of
  sqrt(3) times the log's own per-step odometry error against the reference (so the total per-step
  error has twice the standard deviation), scaled with the step's translation and rotation
  (``own_odometry_error``); the same errors on the control's arcs and on the exact increments
  (``Recording.odometry``, which ``exact_odometry`` composes).
* ``urg``: range5.6 and beams/2 and fov120 together (a short, coarse, narrow laser).

Usage::

    python benchmarks/sensor_variants.py ../shared/datasets/carmen --seeds 3 --out /tmp/sv \
        [--variants range5.6,rate/2] [--logs csail,fhw] [--steps freiburg-079=1500] [--set exact_odometry=true]

``--seeds`` takes a count N (seeds 0..N-1) or a list (``3,4,5``). Writes ``OUT/variants.md`` and
``OUT/variants.json`` (per variant and log: every seed's ATE RMSE, the median and the largest, the
odometry ATE, the scans) and keeps the variant logs under ``OUT/logs``
(``magslam-warp eval OUT/logs/NAME_VARIANT.log --reference OUT/logs/NAME_VARIANT_ref.txt`` reproduces a cell,
except ``odom2x``, which lives in memory).
"""

from __future__ import annotations

import argparse
import dataclasses
import gzip
import json
import math
import warnings
from pathlib import Path

import numpy as np

from magslam_warp.cli.common import parse_config_overrides
from magslam_warp.engine.config import design_config
from magslam_warp.evaluation.accuracy import AccuracyCase, evaluate_accuracy, odometry_error
from magslam_warp.io import load_recording
from magslam_warp.io.reference import read_reference
from magslam_warp.recording import Recording, pose_increments, wrap_angle

VARIANTS = ("none", "range5.6", "range10", "beams/2", "beams/4", "fov120", "rate/2", "dropout5", "odom2x", "urg")
GEOMETRY_PARAMS = ("laser_front_laser_fov", "laser_front_laser_resolution", "robot_front_laser_max",
                   "laser_frontlaser_resolution")


def _flaser_parts(tokens: list[str]) -> tuple[int, list[str], list[str]]:
    n = int(tokens[1])
    return n, tokens[2:2 + n], tokens[2 + n:]


def transform_log(text: str, variant: str, angles: np.ndarray, seed: int = 0) -> tuple[str, np.ndarray]:
    """A log's text as ``variant``'s sensor would have written it; also the kept scans' indices.

    ``angles`` are the beam angles [rad] the reader gives the original log's FLASER lines (evenly
    spaced; the shared logs' SICKs: 180 or 360/361 beams over 180 deg).
    """
    deg = np.degrees(np.asarray(angles, float))
    inc = float(np.median(np.diff(deg)))
    rng = np.random.default_rng(seed)
    parts = set(variant.split("+")) if variant != "urg" else {"range5.6", "beams/2", "fov120"}
    out, kept, scan = [], [], -1
    params: list[str] = []
    for line in text.splitlines():
        tokens = line.split()
        if (tokens and tokens[0] == "PARAM" and len(tokens) > 1 and tokens[1] in GEOMETRY_PARAMS
                and (tokens[1] != "robot_front_laser_max" or "range5.6" in parts or "range10" in parts)):
            continue                      # replaced by the variant's own below
        if not tokens or tokens[0] != "FLASER":
            out.append(line)
            continue
        scan += 1
        if "rate/2" in parts and scan % 2 == 1:
            continue
        n, ranges, tail = _flaser_parts(tokens)
        r = np.array([float(v) for v in ranges])
        if n != deg.size:
            raise ValueError(f"scan {scan}: {n} beams, the log's first has {deg.size}")
        step = 1
        keep = np.ones(n, bool)
        if "fov120" in parts:
            keep &= (deg >= -60.0 - 1e-3) & (deg < 60.0 - 1e-3)
        for k in (2, 4):
            if f"beams/{k}" in parts:
                step = k
        idx = np.flatnonzero(keep)[::step]
        r = r[idx]
        for limit in (5.6, 10.0):
            if f"range{limit:g}" in parts:
                r = np.where(r >= limit, limit, r)
        if "dropout5" in parts:
            r = np.where(rng.random(r.size) < 0.05, 0.0, r)
        kept.append(scan)
        out.append(" ".join(["FLASER", str(r.size), *[f"{v:.3f}" if v else "0" for v in r], *tail]))
        if not params:
            res = inc * step
            fov = -2.0 * deg[idx[0]]          # the reader starts a FLASER scan at -fov / 2
            params = [f"PARAM laser_front_laser_fov {fov:g} nohost 0",
                      f"PARAM laser_front_laser_resolution {res:g} nohost 0"]
            for limit in (5.6, 10.0):
                if f"range{limit:g}" in parts:
                    params.append(f"PARAM robot_front_laser_max {limit:g} nohost 0")
    return "\n".join(params + out) + "\n", np.asarray(kept)


def own_odometry_error(recording: Recording, reference: np.ndarray) -> tuple[float, float, float]:
    """The log's own odometry error per unit of motion: (a [m/m], b [rad/rad], c [rad/m]).

    Per step with reference poses at both ends, the odometry's increment (forward, lateral, dyaw)
    is compared with the reference's; a fits the translation error to ``a |d|`` and b, c the
    heading error to ``b |dyaw| + c |d|`` by least squares on the squared errors (GMapping's
    srr / stt / srt structure).
    """
    odo = pose_increments(recording.dead_reckoning(restart_at_hijack=False))[1:]
    ref = pose_increments(np.asarray(reference, float))[1:]
    # steps whose odometry fell silent (the reader's odometry gaps) are not the odometry's error
    good = np.all(np.isfinite(ref), axis=1) & np.all(recording.unobserved_motion[1:] == 0, axis=1)
    odo, ref = odo[good], ref[good]
    dist = np.hypot(ref[:, 0], ref[:, 1])
    err_t = np.hypot(odo[:, 0] - ref[:, 0], odo[:, 1] - ref[:, 1])
    err_r = np.abs(wrap_angle(odo[:, 2] - ref[:, 2]))
    a = math.sqrt(np.sum(err_t ** 2) / max(np.sum(dist ** 2), 1e-12))
    design = np.column_stack([np.abs(ref[:, 2]) ** 2, dist ** 2])
    b2, c2 = np.clip(np.linalg.lstsq(design, err_r ** 2, rcond=None)[0], 0.0, None)
    return a, math.sqrt(b2), math.sqrt(c2)


def noisy_odometry(recording: Recording, reference: np.ndarray, factor: float = 2.0, seed: int = 0) -> Recording:
    """``recording`` with its per-step odometry error ``factor`` times the log's own (see module)."""
    a, b, c = own_odometry_error(recording, reference)
    extra = math.sqrt(max(factor ** 2 - 1.0, 0.0))
    rng = np.random.default_rng(seed)
    ctrl = recording.control.astype(np.float64).copy()
    dt = ctrl[:, 0]
    dist = np.abs(ctrl[:, 1] * dt)
    turn = np.abs(ctrl[:, 2] * dt)
    moved = dt > 0
    dd = rng.normal(0.0, 1.0, dt.size) * extra * a * dist
    dr = rng.normal(0.0, 1.0, dt.size) * extra * (b * turn + c * dist)
    ctrl[moved, 1] += dd[moved] / dt[moved]
    ctrl[moved, 2] += dr[moved] / dt[moved]
    odometry = None
    if recording.odometry is not None:
        # the same errors on the exact increments (which the particle design composes): the translation
        # stretched by the arc's error along its own direction, the turn's added
        odometry = recording.odometry.astype(np.float64).copy()
        stretch = np.where(moved & (dist > 0), 1.0 + dd / np.where(dist > 0, dist, 1.0), 1.0)
        odometry[:, :2] *= stretch[:, None]
        odometry[moved, 2] += dr[moved]
        odometry = odometry.astype(np.float32)
    return dataclasses.replace(recording, control=ctrl.astype(np.float32), odometry=odometry)


def make_case(log: Path, variant: str, out: Path, steps: int | None) -> AccuracyCase:
    """The variant of ``log`` as an AccuracyCase (its log and reference written under ``out``)."""
    name = log.name.replace("_raw.log.gz", "")
    ref_path = log.with_name(f"{name}_ref.txt")
    table = np.loadtxt(ref_path, ndmin=2)
    tag = variant.replace("/", "-")
    if variant in ("none", "odom2x"):
        path, rows = log, table
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            angles = load_recording(log).beam_angles
        text, kept = transform_log(gzip.decompress(log.read_bytes()).decode("latin-1"), variant, angles)
        position = {int(s): k for k, s in enumerate(kept)}
        rows = np.array([[position[int(r[0])], *r[1:]] for r in table if int(r[0]) in position])
        path = out / f"{name}_{tag}.log"
        path.write_text(text)
    ref_out = out / f"{name}_{tag}_ref.txt"
    np.savetxt(ref_out, rows, fmt=["%d", "%.6f", "%.6f", "%.6f", "%.6f"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec = load_recording(path)
        pose = read_reference(ref_out, rec).pose
    if variant == "odom2x":
        rec = noisy_odometry(rec, pose)
    if steps is not None and steps < rec.step_count:
        rec, pose = rec.slice(0, steps), pose[:steps]
    return AccuracyCase(name, rec, pose, "index", str(path))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("datasets", type=Path, help="Folder with NAME_raw.log.gz and NAME_ref.txt")
    parser.add_argument("--seeds", default="3", help="N (seeds 0..N-1) or a list A,B,C")
    parser.add_argument("--variants", default=",".join(VARIANTS))
    parser.add_argument("--logs", default="csail,fhw,seattle,freiburg-079")
    parser.add_argument("--steps", action="append", default=[], help="NAME=N: only the first N scans of NAME")
    parser.add_argument("--set", action="append", default=[], dest="sets", help="FilterConfig FIELD=VALUE")
    parser.add_argument("--out", type=Path, default=Path("sensor-variants"))
    args = parser.parse_args()
    config = design_config("particle").replace(**parse_config_overrides(args.sets))
    steps = {k: int(v) for k, v in (s.split("=") for s in args.steps)}
    (args.out / "logs").mkdir(parents=True, exist_ok=True)
    results_path = args.out / "variants.json"
    results = json.loads(results_path.read_text()) if results_path.exists() else {}
    for variant in args.variants.split(","):
        for name in args.logs.split(","):
            case = make_case(args.datasets / f"{name}_raw.log.gz", variant, args.out / "logs", steps.get(name))
            seeds = [int(v) for v in args.seeds.split(",")] if "," in args.seeds else list(range(int(args.seeds)))
            res = evaluate_accuracy([case], config, seeds, device="cpu", isolate=False)
            ates = [r.ate.rmse_m for r in res.runs]
            odo = odometry_error(case.recording, case.reference).rmse_m
            results[f"{variant} {name}"] = {"variant": variant, "log": name, "seeds": seeds, "ate": ates,
                                            "median": float(np.median(ates)), "largest": float(max(ates)),
                                            "odometry": odo, "scans": case.recording.step_count,
                                            "beams": case.recording.beam_count,
                                            "range_max": case.recording.range_max,
                                            "wall_s": [r.wall_s for r in res.runs], "sets": args.sets}
            print(f"{variant:9s} {name:13s} ATE {' '.join(f'{a:.3f}' for a in ates)}  median "
                  f"{np.median(ates):.3f} largest {max(ates):.3f}  odometry {odo:.3f}  "
                  f"({case.recording.step_count} scans, {case.recording.beam_count} beams)", flush=True)
            results_path.write_text(json.dumps(results, indent=1))
    lines = ["| variant | log | scans | beams | median / largest ATE [m] | odometry [m] | seeds |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for v in results.values():
        lines.append(f"| {v['variant']} | {v['log']} | {v['scans']} | {v['beams']} | {v['median']:.3f} / "
                     f"{v['largest']:.3f} | {v['odometry']:.3f} | {' '.join(f'{a:.3f}' for a in v['ate'])} |")
    (args.out / "variants.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
