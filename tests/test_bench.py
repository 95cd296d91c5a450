"""The benchmark helpers and `magslam-warp bench`: the distance field, the NumPy reference, the
engine's traversal against it on every device, the map image reader and the bench commands (the
distance-field kernels are tested in test_raycast_variants.py)."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp
from typer.testing import CliRunner

from bench_support import load_benchmark
from magslam_warp.cli.main import app
from magslam_warp.errors import MagslamError
from magslam_warp.kernels.raycast import launch_cast_rays

br = load_benchmark("bench_raycast")


def _random_map(rng, h=37, w=53, density=0.08):
    occ = rng.random((h, w)) < density
    occ[10:12, 5:40] = True          # a wall
    occ[20:30, w - 8] = True
    return occ


def test_chessboard_distance_matches_brute_force():
    rng = np.random.default_rng(1)
    for density in (0.02, 0.1, 0.4):
        occ = _random_map(rng, 29, 41, density)
        got = br.chessboard_distance(occ)
        oy, ox = np.nonzero(occ)
        yy, xx = np.mgrid[0:occ.shape[0], 0:occ.shape[1]]
        want = np.max(np.stack([np.abs(yy[..., None] - oy), np.abs(xx[..., None] - ox)]), axis=0).min(axis=2)
        np.testing.assert_array_equal(got, np.minimum(want, 255))
    assert br.chessboard_distance(np.zeros((3, 4), bool), cap=9).max() == 9


def test_block_field_is_the_distance_between_blocks():
    occ = np.zeros((13, 18), bool)
    occ[5, 9] = True                    # block (1, 2) of the 4 x 4 blocks
    got = br.block_field(occ)
    assert got.shape == (4, 5)
    by, bx = np.mgrid[0:4, 0:5]
    np.testing.assert_array_equal(got, np.maximum(np.abs(by - 1), np.abs(bx - 2)))


def test_tile_field_layout():
    values = np.arange(20 * 13).reshape(20, 13) % 251
    flat = br.tile_field(values.astype(np.uint8))
    tiles_x = 2
    for iy, ix in [(0, 0), (7, 7), (8, 0), (0, 8), (19, 12), (13, 9)]:
        index = ((iy // 8) * tiles_x + ix // 8) * 64 + (iy % 8) * 8 + ix % 8
        assert flat[index] == values[iy, ix]


def test_reference_cast_hand_cases():
    occ = np.zeros((10, 10), bool)
    occ[:, 7] = True                 # a wall at x in [7, 8) cells
    occ[2, 2] = True
    cell = 0.5
    q = np.array([[2.25 * cell, 5.5 * cell, 0.0],            # +x: hits the wall 4.75 cells away
                  [2.25 * cell, 5.5 * cell, np.pi],          # -x: leaves the grid -> max range
                  [2.5 * cell, 2.5 * cell, 1.0],             # starts in an occupied cell -> 0
                  [0.5 * cell, 0.5 * cell, np.pi / 4]],      # diagonal: enters cell (2, 2) at t = 1.5 sqrt 2
                 np.float32)
    got = br.reference_cast(occ, q, cell, max_range=20 * cell)
    np.testing.assert_allclose(got / cell, [4.75, 20.0, 0.0, 1.5 * np.sqrt(2)], atol=1e-5)
    short = br.reference_cast(occ, q[:1], cell, max_range=3 * cell)
    assert short[0] == pytest.approx(3 * cell)


def test_engine_traversal_agrees_with_the_float64_reference(device):
    """The engine's cast (``dda``, the benchmark's baseline) on a random map with a wall: every ray
    within one cell of ``reference_cast`` and at least 99 % within its exactness tolerance."""
    rng = np.random.default_rng(7)
    occ = _random_map(rng)
    cell, max_cells = 0.05, 40.0
    q = br.random_free_queries(occ, 3000, cell, rng)
    want = br.reference_cast(occ, q, cell, max_cells * cell)
    h, w = occ.shape
    out = wp.full(len(q), np.nan, dtype=wp.float32, device=device)
    launch_cast_rays(wp.array(occ.astype(np.uint8).ravel(), dtype=wp.uint8, device=device),
                     wp.array(q, dtype=wp.vec3, device=device), out, width=w, height=h, origin_x=0.0, origin_y=0.0,
                     cell_size=cell, max_range=max_cells * cell, device=device)
    err = np.abs(out.numpy() - want) / cell
    assert err.max() <= 1.0
    assert np.mean(err <= br.EXACT_CELLS) >= 0.99
    assert (want < max_cells * cell - 1e-6).mean() > 0.5


def test_load_occupancy_image_png_and_pgm(tmp_path):
    from PIL import Image

    pixels = np.full((4, 6), 250, np.uint8)
    pixels[0, 1] = 10                 # top row of the image = largest y
    Image.fromarray(pixels, mode="L").save(tmp_path / "m.png")
    occ = br.load_occupancy_image(tmp_path / "m.png")
    assert occ.shape == (4, 6) and occ.sum() == 1 and occ[3, 1]
    (tmp_path / "m.pgm").write_bytes(b"P5\n6 4\n255\n" + pixels.tobytes())
    np.testing.assert_array_equal(br.load_occupancy_image(tmp_path / "m.pgm"), occ)
    (tmp_path / "bad.png").write_bytes(b"not an image")
    with pytest.raises(MagslamError, match="bad.png"):
        br.load_occupancy_image(tmp_path / "bad.png")
    (tmp_path / "m.bmp").write_bytes(b"BM")
    with pytest.raises(MagslamError, match="unsupported"):
        br.load_occupancy_image(tmp_path / "m.bmp")


def test_bench_raycast_command_prints_agreement_and_appends(tmp_path):
    from PIL import Image

    rng = np.random.default_rng(3)
    occ = _random_map(rng, 40, 60)
    Image.fromarray(np.where(occ[::-1], 0, 255).astype(np.uint8), mode="L").save(tmp_path / "tiny.png")
    md = tmp_path / "B.md"
    result = CliRunner().invoke(app, ["bench", "raycast", str(tmp_path / "tiny.png"), "--resolution", "0.1",
                                      "--rays", "3000", "--max-range", "50", "--device", "cpu", "--repeats", "1",
                                      "--sample", "500", "--transfer-rays", "0", "--append", str(md)])
    assert result.exit_code == 0, result.output
    for method in br.METHODS:
        assert f"agreement {method}: " in result.output
        assert "100.00% within one cell" in result.output.split(f"agreement {method}: ")[1].splitlines()[0]
    text = md.read_text()
    assert text.startswith("# Benchmarks") and "## Ray casting" in text and "Warp " in text and "| march " in text


def test_bench_raycast_bad_input_is_one_line_error(tmp_path):
    (tmp_path / "x.pgm").write_bytes(b"P7 nonsense")
    result = CliRunner().invoke(app, ["bench", "raycast", str(tmp_path / "x.pgm"), "--device", "cpu"])
    assert result.exit_code == 2
    assert "x.pgm" in result.output and "Traceback" not in result.output
    result = CliRunner().invoke(app, ["bench", "raycast", "--device", "cpu", "--methods", "warp-speed"])
    assert result.exit_code == 2 and "warp-speed" in result.output


def test_bench_step_command_times_the_full_step(tmp_path):
    md = tmp_path / "B.md"
    result = CliRunner().invoke(app, ["bench", "step", "--device", "cpu", "--sizes", "2x64", "--entries", "2",
                                      "--warmup", "2", "--append", str(md)])
    assert result.exit_code == 0, result.output
    row = [line for line in result.output.splitlines() if line.startswith("| 2 ")]
    assert len(row) == 1
    cells = [c.strip() for c in row[0].strip("|").split("|")]
    assert cells[1] == "64" and float(cells[3]) > 0          # ms/step
    # 2 runs x 64 particles x ceil(181 / 4) beams per step
    assert float(cells[6]) == pytest.approx(2 * 64 * 46 / (float(cells[3]) / 1e3), rel=2e-3)
    assert "laser" in cells[8]                                # the profiled shares name the stages
    assert "## Filter step" in md.read_text()


def test_bench_step_and_sweep_refuse_bad_arguments(tmp_path):
    result = CliRunner().invoke(app, ["bench", "step", "--device", "cpu", "--sizes", "10by3"])
    assert result.exit_code == 2 and "10by3" in result.output
    result = CliRunner().invoke(app, ["bench", "sweep", str(tmp_path / "missing"), "--device", "cpu"])
    assert result.exit_code == 2 and "missing" in result.output
    result = CliRunner().invoke(app, ["bench", "sweep", "--device", "cpu", "--jobs", "lunch"])
    assert result.exit_code == 2 and "lunch" in result.output


def test_bench_report_replicates_a_store_to_more_seeds_with_the_reports_inputs(tmp_path):
    """bench_report.replicate_store: every record copied to each new seed with its own run id and
    curve file, the seeds in config.json widened; the result is a store the report reads."""
    from magslam_warp.report import load_store, summarize
    from report_fixtures import write_fake_store

    rb = load_benchmark("bench_report")
    source = write_fake_store(tmp_path / "src")
    src = load_store(source)
    n = rb.replicate_store(source, tmp_path / "big", seeds=7)
    big = load_store(tmp_path / "big")
    have = sorted({r["seed"] for r in src.records})
    per_seed = {s: [r for r in src.records if r["seed"] == s] for s in have}
    assert n == len(big.records) == sum(len(per_seed[have[s % len(have)]]) for s in range(7))
    assert len({r["run_id"] for r in big.records}) == n and sorted({r["seed"] for r in big.records}) == list(range(7))
    for r in big.records:
        assert f":s{r['seed']}:" in r["run_id"] and (tmp_path / "big" / r["curve"]).is_file()
    assert big.config["seeds"] == list(range(7))
    assert summarize(big).setup["runs"] == n


def test_compare_stores_ignores_elapsed_s_only(tmp_path, capsys):
    import json
    import shutil

    from report_fixtures import write_fake_store

    cs = load_benchmark("compare_stores")
    a = write_fake_store(tmp_path / "a")
    shutil.copytree(a, tmp_path / "b")
    runs = tmp_path / "b" / "runs.jsonl"
    recs = [json.loads(line) for line in runs.read_text().splitlines()]
    runs.write_text("".join(json.dumps(dict(r, elapsed_s=99.0)) + "\n" for r in reversed(recs)))
    assert cs.main([str(a), str(tmp_path / "b")]) == 0
    assert f"identical but elapsed_s: {len(recs)}" in capsys.readouterr().out
    recs[0]["ate_m"] = 123.0
    runs.write_text("".join(json.dumps(r) + "\n" for r in recs))
    assert cs.main([str(a), str(tmp_path / "b")]) == 1
    assert recs[0]["run_id"] in capsys.readouterr().out


@pytest.mark.parametrize("design", ["shared", "particle"])
def test_bench_forks_finds_the_engines_copies_equal_to_the_former_ones(tmp_path, design):
    """bench_forks.py on a tiny recording: the engine's batched fork and snapshot copies and the
    former per-copy ones (kept in the script) leave the same state byte for byte (exit 0), with 3
    (5 with a map per particle) launches for 3 forks against 34 (30) calls a fork."""
    from magslam_warp.io import save_recording
    from test_engine_support import make_recording

    path = tmp_path / "tiny.txt"
    save_recording(make_recording(30, seed=1), path)
    md = tmp_path / "B.md"
    bf = load_benchmark("bench_forks")
    assert bf.main([str(path), "--map", design, "--parents", "3", "--entry", "6", "--repeat", "1", "--append",
                    str(md), "--set", "particle_count=8", "--set", "hijack_particle_count=32"]) == 0
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in md.read_text().splitlines()
            if line.startswith(f"| {design}")]
    calls = {(r[1], r[3]): int(r[4]) for r in rows}
    per_fork = 30 if design == "particle" else 34
    assert calls[("forks", "batched")] == (5 if design == "particle" else 3)
    assert calls[("forks", "former")] == 3 * per_fork
    assert calls[("snapshots", "batched")] <= 2 and all(r[-1] == "yes" for r in rows)
