"""A fake sweep results store with known numbers, for the report's tests.

Layout and record keys follow docs/CONTRACTS.md ("Sweep results store"). The outcomes are laid out
by hand so that the expected statistics can be written down without running the report:

``hall-a``: 10 seeds x 2 hijack points = 20 pairs, numbered j = seed * 2 + hijack_index.
    laser succeeds for j in 0..5 (6/20), laser+mag for j in 1..17 (17/20):
    both = 5 (j 1..5), only laser b = 1 (j 0), only laser+mag c = 12 (j 6..17), neither = 2.
``hall-b``: 5 seeds x 2 hijack points = 10 pairs, j = seed * 2 + hijack_index.
    laser succeeds for j in 0..1 (2/10), laser+mag for j in 0..7 (8/10): b = 0, c = 6.
Pooled: laser 8/30, laser+mag 25/30, b = 1, c = 18.

A successful run relocalizes after ``10 + j`` iterations (laser+mag) or ``30 + j`` (laser);
a failed one never does (``iterations_to_relocalize`` null, censored at the budget 60).
Hijack points sit at 12.5 m (index 0) and 31.0 m (index 1) along the path.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

BUDGET = 60
THRESHOLDS = {"position_m": 0.5, "yaw_deg": 15.0, "hold_steps": 50}
HIJACK_S = {0: 12.5, 1: 31.0}
DESIGN = {
    "hall-a": {"seeds": 10, "laser": set(range(0, 6)), "laser+mag": set(range(1, 18))},
    "hall-b": {"seeds": 5, "laser": {0, 1}, "laser+mag": set(range(0, 8))},
}


def run_id(recording: str, seed: int, hijack_index: int, mode: str) -> str:
    return f"{recording}:s{seed}:h{hijack_index}:{mode}"


def _record(recording: str, seed: int, hidx: int, mode: str, ok: bool, j: int) -> dict:
    rid = run_id(recording, seed, hidx, mode)
    iters = (10 + j if mode == "laser+mag" else 30 + j) if ok else None
    return {
        "run_id": rid, "recording": recording, "recording_path": f"datasets/{recording}.txt",
        "seed": seed, "mode": mode, "hijack_index": hidx, "hijack_kind": "injected",
        "hijack_step": 200 + 300 * hidx, "hijack_gap": 100, "hijack_s_m": HIJACK_S[hidx],
        "hijack_xy": [HIJACK_S[hidx], 0.0], "loop_closed": ok, "iterations_to_relocalize": iters,
        "reloc_budget": BUDGET, "post_hijack_median_error_m": (0.1 + 0.01 * j) if ok else 3.0 + 0.1 * j,
        "final_position_error_m": 0.08 if ok else 4.0, "final_yaw_error_deg": 1.2 if ok else 90.0,
        "ate_m": 0.2 if ok else 2.5, "map_consistency": 0.95 if ok else 0.6, "reference": "ground_truth",
        "curve": f"curves/{rid.replace(':', '_')}.npz", "thresholds": dict(THRESHOLDS),
        "particles": 300, "hijack_particles": 4000, "elapsed_s": 1.5,
    }


def _curve(iters: int | None, length: int = 120) -> dict:
    it = np.arange(length)
    err = np.full(length, 4.0)
    if iters is not None:
        err[iters:] = 0.2
    return {"iteration": it, "position_error_m": err, "yaw_error_deg": np.where(err < 1, 2.0, 60.0)}


def hallway_map(width: int = 200, height: int = 40) -> np.ndarray:
    """A 20 m x 4 m hallway at 0.1 m cells: walls on the long sides, doors every 4 m."""
    lo = np.full((height, width), -2.0)
    lo[:3, :] = 4.0
    lo[-3:, :] = 4.0
    for x in range(20, width, 40):
        lo[-3:, x:x + 8] = -2.0
    lo[:, :2] = 4.0
    lo[:, -2:] = 4.0
    return lo


def _write_figdata(root: Path, recording: str = "hall-a", seed: int = 0, hidx: int = 0) -> None:
    rng = np.random.default_rng(5)
    grid = np.array([-1.0, -2.0, 0.1])
    truth = np.array([[6.0, 0.0, 0.0], [6.5, 0.0, 0.0], [8.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    iters = np.array([0, 5, 20, 40])
    lo = hallway_map()
    traj = np.c_[np.linspace(0, 18, 100), np.zeros(100), np.zeros(100)]
    for mode in ("laser", "laser+mag"):
        snaps = []
        for k, t in enumerate(truth):
            uniform = rng.uniform([-1, -2, -np.pi], [19, 2, np.pi], (800, 3))
            spread = 10.0 / (1 + 2 * k) if mode == "laser+mag" else 0.0
            if mode == "laser+mag" and k:
                snaps.append(t + rng.normal(0, 1, (800, 3)) * [spread * 0.2, 0.2, 0.1])
            else:
                snaps.append(uniform)
        offset = 0.0 if mode == "laser+mag" else 4.0
        np.savez(root / "figdata" / f"{run_id(recording, seed, hidx, mode).replace(':', '_')}.npz",
                 run_id=np.array(run_id(recording, seed, hidx, mode)), mode=np.array(mode),
                 recording=np.array(recording), seed=np.array(seed), hijack_index=np.array(hidx),
                 occupancy=lo, occupancy_at_hijack=lo, grid=grid, snapshot_iterations=iters,
                 snapshots=np.stack(snaps), truth_poses=truth, estimates=truth + [0.3, 0.0, 0.0],
                 trajectory=traj + [0.0, 0.0, 0.0], reference=traj - [offset, 0.0, 0.0])


def write_fake_store(root, *, torn_tail: bool = False, curves: bool = True, figdata: bool = True,
                     config: bool = True) -> Path:
    """Write the store described in the module docstring under ``root``; returns ``root``."""
    root = Path(root)
    (root / "curves").mkdir(parents=True, exist_ok=True)
    (root / "figdata").mkdir(exist_ok=True)
    lines = []
    for recording, design in DESIGN.items():
        for seed in range(design["seeds"]):
            for hidx in (0, 1):
                j = seed * 2 + hidx
                for mode in ("laser", "laser+mag"):
                    rec = _record(recording, seed, hidx, mode, j in design[mode], j)
                    lines.append(json.dumps(rec))
                    if curves:
                        np.savez(root / rec["curve"], **_curve(rec["iterations_to_relocalize"]))
    text = "\n".join(lines) + "\n"
    if torn_tail:
        text += lines[0][: len(lines[0]) // 2]
    (root / "runs.jsonl").write_text(text, encoding="utf-8")
    if config:
        cfg = {
            "seeds": list(range(10)), "hijacks": 2, "hijack_gap": 100, "modes": ["laser", "laser+mag"],
            "filter": {"particle_count": 300, "hijack_particle_count": 4000, "reloc_iterations": 10},
            "thresholds": dict(THRESHOLDS), "reloc_grace_steps": 50, "reloc_budget": BUDGET,
            "device": {"requested": "cpu", "name": "cpu (CPU)"},
            "software": {"magslam_warp": "0.1.0", "warp": "1.19.0", "numpy": "2.4.6", "python": "3.11.7",
                         "platform": "Linux-test"},
            "recordings": [{"name": n, "path": f"datasets/{n}.txt", "format": "text", "sha256": "ab" * 32,
                            "steps": 900, "hijack_kind": "injected"} for n in DESIGN],
        }
        (root / "config.json").write_text(json.dumps(cfg, indent=1), encoding="utf-8")
    if figdata:
        _write_figdata(root)
    return root
