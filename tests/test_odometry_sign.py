"""Odometry without a sign: the scans decide each step's direction of travel.

The kernel's scan-to-scan scores against a plain NumPy reference, the decision on a synthetic log
whose odometry drives forward where the robot backed up (recovered step for step, nothing reversed
where the odometry has a sign, hijacked and silent steps left alone), and the engine: with
``odometry_sign`` ``"auto"`` (the default) it follows the reversing robot, with ``"logged"`` the odometry
as logged, same seed same result, a run alone as in a batch.
"""

from __future__ import annotations

import dataclasses
import math
import pickle
from types import SimpleNamespace

import numpy as np
import pytest
import warp as wp

from magslam_warp.engine import FilterConfig, RunSpec, odometry_sign, run_batch
from magslam_warp.engine.odometry_sign import (BACKWARD_TOLERANCE, TYPICAL_FIT, decide_signs, even_beams,
                                               motion_recording, moves_backwards, sign_scores, with_signs)
from magslam_warp.errors import MagslamError
from magslam_warp.io._common import motion_from_poses
from magslam_warp.kernels.odometry_sign import launch_sign_scores
from magslam_warp.recording import Recording, derived_values, pose_increments
from magslam_warp.sweep import SweepConfig, run_sources
from magslam_warp.sweep import runner
from magslam_warp.sweep.executors import LocalExecutor
from magslam_warp.sweep.plan import RecordingSource
from magslam_warp.sweep.process_executor import ProcessExecutor
from test_engine_support import laser, room_world
from test_sweep_fakes import FAKE_ENGINE, fake_run_batch, hallway


def reference_agreement(ranges, src, dst, pose, angle_min, angle_step, range_min, range_max, offset, sigma):
    """NumPy, one reading at a time: the agreement of scan ``src`` with scan ``dst`` at ``pose``
    (dst's robot pose in src's robot frame)."""
    tx, ty, th = pose
    n = ranges.shape[1]
    total = 0.0
    for i in range(n):
        r = ranges[src, i]
        if not (range_min < r < range_max):
            continue
        a = angle_min + i * angle_step
        world = np.array([offset + r * math.cos(a), r * math.sin(a)])         # in src's robot frame
        rot = np.array([[math.cos(th), math.sin(th)], [-math.sin(th), math.cos(th)]])
        q = rot @ (world - np.array([tx, ty])) - np.array([offset, 0.0])      # in dst's laser frame
        rho = math.hypot(*q)
        f = (math.atan2(q[1], q[0]) - angle_min) / angle_step
        j = math.floor(f)
        if not (0 <= j and j + 1 < n):
            continue
        near = [ranges[dst, k] for k in (j, j + 1) if range_min < ranges[dst, k] < range_max]
        errors = [abs(rho - v) for v in near]
        if len(near) == 2:                   # on one surface: the range between the two beams
            errors.append(abs(rho - ((j + 1 - f) * ranges[dst, j] + (f - j) * ranges[dst, j + 1])))
        if errors:
            total += math.exp(-0.5 * (min(errors) / sigma) ** 2)
    return total


def reference_scores(ranges, increments, turns, shifts, **kw):
    steps = ranges.shape[0]
    out = np.zeros((steps, 2, turns.size * shifts.size))
    for k in range(1, steps):
        for h, sign in enumerate((1.0, -1.0)):
            d = sign * increments[k, :2].astype(np.float64)
            length = math.hypot(*d)
            u = d / length if length > 0 else np.array([1.0, 0.0])
            for p in range(out.shape[2]):
                t = d + shifts[p % shifts.size] * u
                th = increments[k, 2] + turns[p // shifts.size]
                c, s = math.cos(th), math.sin(th)
                back = (-(c * t[0] + s * t[1]), -(-s * t[0] + c * t[1]), -th)
                out[k, h, p] = (reference_agreement(ranges, k - 1, k, (t[0], t[1], th), **kw)
                                + reference_agreement(ranges, k, k - 1, back, **kw))
    return out


def test_the_sign_scores_match_the_numpy_reference():
    rng = np.random.default_rng(5)
    steps, beams = 5, 23
    angles = np.linspace(-1.4, 1.4, beams)
    poses = np.cumsum(np.column_stack([rng.uniform(-0.2, 0.3, steps), rng.uniform(-0.1, 0.1, steps),
                                       rng.uniform(-0.1, 0.1, steps)]), axis=0)
    poses[0] = (-1.0, 0.5, 0.1)
    ranges = np.array([laser(room_world(), p, angles, 6.0) for p in poses], np.float32)
    ranges += rng.normal(0, 0.01, ranges.shape).astype(np.float32)
    ranges[1, 3] = np.nan                    # a dropout
    ranges[2, 0] = 0.01                      # below range_min
    increments = pose_increments(poses).astype(np.float32)
    increments[3, :2] = 0.0                  # a turn in place: no direction of travel
    turns = np.array([-0.01, 0.0, 0.02], np.float32)
    shifts = np.array([-0.03, 0.0, 0.05], np.float32)
    kw = dict(angle_min=float(angles[0]), angle_step=float(angles[1] - angles[0]), range_min=0.05, range_max=6.0,
              offset=0.12, sigma=0.03)
    for device in wp.get_cuda_devices() + [wp.get_device("cpu")]:
        scores = wp.zeros((steps, 2, 9), dtype=wp.float32, device=device)
        launch_sign_scores(wp.array(ranges, dtype=wp.float32, device=device),
                           wp.array(increments, dtype=wp.float32, device=device),
                           wp.array(turns, dtype=wp.float32, device=device),
                           wp.array(shifts, dtype=wp.float32, device=device), scores, angle_min=kw["angle_min"],
                           angle_step=kw["angle_step"], range_min=0.05, range_max=6.0, laser_offset=0.12, sigma=0.03,
                           device=device)
        want = reference_scores(ranges, increments, turns, shifts, **kw)
        assert want[1:].max() > 10                                  # the scans overlap: the test scores something
        np.testing.assert_allclose(scores.numpy(), want, rtol=1e-4, atol=2e-3)


BACK = (slice(14, 24), slice(33, 36))
"""The steps the robot backs up in :func:`reversing_log`."""


def reversing_log(signed: bool = False, beams: int = 61, seed: int = 2) -> tuple[Recording, np.ndarray]:
    """A robot in the room that drives 0.1 m a step, backs up twice (steps 14-23 and 33-35), turns on
    the way; the odometry logs the speed's magnitude (``signed`` False) or the true move. Returns the
    recording and the true poses."""
    rng = np.random.default_rng(seed)
    steps = 48
    poses = [np.array([3.0, -0.6, 0.05])]
    back = np.zeros(steps, bool)
    for part in BACK:
        back[part] = True
    for k in range(1, steps):
        x, y, th = poses[-1]
        turn = 0.06 if 26 <= k < 31 else 0.0
        d = -0.1 if back[k] else 0.1
        poses.append(np.array([x + d * math.cos(th), y + d * math.sin(th), th + turn]))
    poses = np.array(poses)
    angles = np.linspace(-np.pi / 2, np.pi / 2, beams)
    ranges = np.array([laser(room_world(), p, angles, 8.0) for p in poses])
    ranges = np.where(ranges < 8.0, ranges + rng.normal(0, 0.01, ranges.shape), ranges)
    inc = pose_increments(poses)
    if not signed:
        inc[back, :2] = -inc[back, :2]              # |v|: the odometry drives forward
    odom = [np.zeros(3)]
    for dx, dy, dth in inc[1:]:
        x, y, th = odom[-1]
        odom.append(np.array([x + dx * math.cos(th) - dy * math.sin(th), y + dx * math.sin(th) + dy * math.cos(th),
                              th + dth]))
    time = np.arange(steps, dtype=float) * 0.2
    control = np.column_stack([np.r_[0.0, np.full(steps - 1, 0.2)], motion_from_poses(time, np.array(odom))])
    rec = Recording(time=time, ranges=ranges, beam_angles=angles, range_min=0.05, range_max=8.0, no_return=9.0,
                    control=control, odometry=inc, pose=poses, pose_kind="ground_truth")
    return rec, poses


def true_back() -> np.ndarray:
    back = np.zeros(48, bool)
    for part in BACK:
        back[part] = True
    return back


def test_a_log_whose_odometry_drives_forward_while_the_robot_backs_up_is_recovered():
    rec, poses = reversing_log()
    assert not moves_backwards(rec)
    decision = decide_signs(rec, 0.1)
    assert not decision.signed
    np.testing.assert_array_equal(decision.reversed, true_back())
    assert decision.margin[true_back()].min() > 0.2 and decision.margin[~true_back()].max() <= 0.0
    fixed = with_signs(rec, decision.reversed)
    truth = dataclasses.replace(rec, odometry=pose_increments(poses))
    np.testing.assert_allclose(fixed.dead_reckoning(), truth.dead_reckoning(), atol=1e-4)
    np.testing.assert_allclose(fixed.odometry, pose_increments(poses), atol=1e-5)
    # the arcs: the speed negated, so the control's arc drives the same way back
    assert np.all(fixed.control[true_back(), 1] < 0) and np.all(fixed.control[~true_back(), 1] >= 0)
    np.testing.assert_allclose(dataclasses.replace(fixed, odometry=None).dead_reckoning()[:, :2],
                               truth.dead_reckoning()[:, :2], atol=0.02)
    assert decision.summary().startswith("the odometry never moves backwards: 13 step(s) (first 14)")


def test_odometry_that_moves_backwards_has_a_sign_and_is_used_as_logged():
    rec, _ = reversing_log(signed=True)
    assert moves_backwards(rec)
    decision = decide_signs(rec, 0.1)
    assert decision.signed and not decision.reversed.any()
    config = FilterConfig(odometry_sign="auto")
    assert motion_recording(rec, config) is rec
    # a backward step within the rounding of logged poses is no sign
    unsigned, _ = reversing_log()
    inc = unsigned.odometry.copy()
    inc[5, 0] = -0.5 * BACKWARD_TOLERANCE
    assert not moves_backwards(dataclasses.replace(unsigned, odometry=inc))
    inc[5, 0] = -2 * BACKWARD_TOLERANCE
    assert moves_backwards(dataclasses.replace(unsigned, odometry=inc))


def test_speeds_without_the_sign_their_poses_have_take_it_from_the_poses():
    # poses integrated with the sign, speeds reported as |v| (gazebo's diff-drive plugin)
    rec, poses = reversing_log(signed=True)
    control = rec.control.copy()
    control[:, 1] = np.abs(control[:, 1])
    unsigned = dataclasses.replace(rec, control=control)
    fixed = motion_recording(unsigned, FilterConfig(odometry_sign="auto"))
    np.testing.assert_array_equal(fixed.control, rec.control)
    assert fixed.odometry is unsigned.odometry                    # the increments already had it
    assert motion_recording(unsigned, FilterConfig(odometry_sign="logged")) is unsigned
    # speeds that go negative somewhere have a sign: as logged
    assert motion_recording(rec, FilterConfig(odometry_sign="auto")) is rec


def test_hijacked_and_silent_steps_keep_their_sign_and_a_scan_too_short_to_tell_keeps_it_too():
    rec, _ = reversing_log()
    hijack = np.zeros(rec.step_count, bool)
    hijack[15] = True
    silent = np.zeros((rec.step_count, 2), np.float32)
    silent[20] = (0.5, 0.0)
    odd = dataclasses.replace(rec, hijack=hijack, unobserved_motion=silent)
    reversed_ = decide_signs(odd, 0.1).reversed
    want = true_back()
    want[[15, 20]] = False
    np.testing.assert_array_equal(reversed_, want)
    # a step of 1 mm: both moves score alike, the margin is not met
    inc = rec.odometry.copy()
    inc[18, :2] *= 0.01
    assert not decide_signs(dataclasses.replace(rec, odometry=inc), 0.1).reversed[18]
    # a recording without laser, or of one scan: nothing to tell by
    single = rec.slice(0, 1)
    assert not decide_signs(single, 0.1).reversed.any() and "no scan pair" in decide_signs(single, 0.1).summary()
    # unevenly spaced beams: no scoring, the odometry as logged
    angles = rec.beam_angles.copy()
    angles[10] += 0.3 * (angles[1] - angles[0])
    uneven = dataclasses.replace(rec, beam_angles=angles)
    assert even_beams(uneven) is None
    assert not decide_signs(uneven, 0.1).reversed.any()


def test_scans_that_do_not_fit_at_the_odometry_decide_nothing():
    # odometry whose heading is 0.1 rad off every step: consecutive scans no longer fit at its
    # pose within the window, the two hypotheses both fit poorly and their difference is noise
    rec, _ = reversing_log()
    inc = rec.odometry.copy()
    inc[1:, 2] += np.where(np.arange(1, rec.step_count) % 2 == 0, 0.1, -0.1)
    rough = dataclasses.replace(rec, odometry=inc)
    decision = decide_signs(rough, 0.1)
    assert decision.typical_fit < TYPICAL_FIT <= decide_signs(rec, 0.1).typical_fit
    assert not decision.reversed.any() and not decision.signed
    assert "cannot tell" in decision.summary()


def test_the_scores_are_computed_once_per_recording():
    rec, _ = reversing_log()
    first = sign_scores(rec)
    assert sign_scores(rec) is first
    config = FilterConfig(odometry_sign="auto")
    assert motion_recording(rec, config) is motion_recording(rec, config)


def _path(rec, config, seeds=(3,)):
    results = run_batch(rec, config, [RunSpec(seed=s, mode="laser") for s in seeds], device="cpu")
    return [r.trajectory.astype(np.float64) for r in results]


def test_the_engine_follows_the_reversing_robot_by_default_and_the_log_when_asked():
    rec, poses = reversing_log(beams=31)
    auto = FilterConfig(particle_count=4, hijack_particle_count=4, motion_model="odometry", odom_srr=0.0,
                        odom_srt=0.0, odom_str=0.0, odom_stt=0.0, compass_error=0.0)
    assert auto.odometry_sign == "auto"
    logged, = _path(rec, auto.replace(odometry_sign="logged"))
    signed, = _path(rec, auto)
    start = signed[0]
    # without noise each particle composes the odometry: the scans' signs, or the log's
    truth = dataclasses.replace(rec, control=with_signs(rec, true_back()).control, odometry=None)
    np.testing.assert_allclose(signed[:, :2], truth.dead_reckoning(start=start)[:, :2], atol=1e-3)
    as_logged = dataclasses.replace(rec, odometry=None).dead_reckoning(start=start)
    np.testing.assert_allclose(logged[:, :2], as_logged[:, :2], atol=1e-3)
    assert np.abs(logged[:, :2] - signed[:, :2]).max() > 1.5
    # same seed, same result; a run alone as in a batch
    np.testing.assert_array_equal(signed, _path(rec, auto)[0])
    np.testing.assert_array_equal(signed, _path(rec, auto, seeds=(8, 3))[1])


@pytest.mark.parametrize("changes", [dict(odometry_sign="yes"), dict(odometry_sign_margin=1.0),
                                     dict(odometry_sign_margin=-0.1), dict(odometry_sign_margin=float("nan"))])
def test_bad_odometry_sign_settings_are_refused(changes):
    with pytest.raises(MagslamError, match=next(iter(changes))):
        FilterConfig(**changes)


def test_scans_that_cannot_be_scored_are_reported_as_such_not_as_a_poor_fit():
    """Unevenly spaced beams (the kernel takes them as evenly spaced, so nothing is scored) and
    scans without one valid reading (every range at the maximum) have no scan pair to tell: the
    report said the median pair 'fits its logged move on 0.00 of its readings' (a fit measured on
    nothing), as ``magslam-warp info`` printed it. Nothing is reversed either way."""
    rec, _ = reversing_log()
    angles = rec.beam_angles.astype(np.float64)
    uneven = dataclasses.replace(rec, beam_angles=np.r_[angles[:30], angles[30:] ** 3 / angles[-1] ** 2])
    assert even_beams(uneven) is None
    empty = dataclasses.replace(rec, ranges=np.full_like(rec.ranges, rec.range_max))
    for case in (uneven, empty):
        decision = decide_signs(case, 0.1)
        assert not decision.reversed.any() and not decision.signed
        assert math.isnan(decision.typical_fit)
        assert "no scan pair can tell" in decision.summary()
    assert "not evenly spaced" in decide_signs(uneven, 0.1).summary()


def one_launch_scores(rec):
    """The scores as sign_scores computed them before they were scored in pieces: one launch over
    every step of the recording on the CPU, the best of each window."""
    beams = even_beams(rec)
    turns = np.arange(-odometry_sign.TURN_WINDOW, odometry_sign.TURN_WINDOW + odometry_sign.TURN_STEP / 2,
                      odometry_sign.TURN_STEP, dtype=np.float32)
    device = wp.get_device("cpu")
    scores = wp.zeros((rec.step_count, 2, turns.size), dtype=wp.float32, device=device)
    launch_sign_scores(wp.array(rec.ranges, dtype=wp.float32, device=device),
                       wp.array(np.ascontiguousarray(rec.odometry_increments(), np.float32), dtype=wp.float32,
                                device=device),
                       wp.array(turns, dtype=wp.float32, device=device), wp.zeros(1, dtype=wp.float32, device=device),
                       scores, angle_min=beams[0], angle_step=beams[1], range_min=rec.range_min,
                       range_max=rec.range_max, laser_offset=rec.laser_offset, sigma=odometry_sign.RANGE_SIGMA,
                       device=device)
    return scores.numpy().max(axis=2).astype(np.float64)


def test_scores_in_pieces_equal_one_launch_over_the_whole_log():
    rec, _ = reversing_log()
    want = one_launch_scores(rec)
    assert want[1:].min() > 10
    row = rec.beam_count * 4
    n = rec.step_count
    for steps in (1, 2, 7, n - 2, n - 1, n + 5):
        for parts in (1, 3, n):
            pieces = odometry_sign.step_pieces(rec, parts, chunk_bytes=(steps + 1) * row)
            assert pieces[0][0] == 1 and pieces[-1][1] == n and all(p[1] == q[0] for p, q in zip(pieces, pieces[1:]))
            assert max(b - a for a, b in pieces) <= steps and len(pieces) >= min(parts, n - 1)
            got = np.zeros((n, 2))
            for a, b in pieces:
                got[a:b] = odometry_sign.piece_scores(rec, a, b)
            np.testing.assert_array_equal(got, want, err_msg=f"{steps} steps a launch, {parts} parts")
    best, _ = sign_scores(dataclasses.replace(rec))
    np.testing.assert_array_equal(best, want)


@pytest.mark.skipif(not wp.get_cuda_device_count(), reason="needs a CUDA device")
def test_on_a_gpu_the_scans_are_scored_there_and_decide_as_on_the_cpu():
    rec, _ = reversing_log()
    cpu = sign_scores(rec)
    cuda = sign_scores(rec, "cuda:0")
    assert cuda is not cpu and sign_scores(rec, "cuda:0") is cuda
    np.testing.assert_allclose(cuda[0], cpu[0], rtol=1e-4, atol=2e-3)
    np.testing.assert_array_equal(cuda[1], cpu[1])
    np.testing.assert_array_equal(decide_signs(rec, 0.1, "cuda:0").reversed, decide_signs(rec, 0.1).reversed)
    np.testing.assert_array_equal(decide_signs(rec, 0.1, "cuda:0").reversed, true_back())


def _no_scoring(*args, **kwargs):
    raise AssertionError("the scans were scored again")


def test_a_pickled_recording_takes_its_scores_along(monkeypatch):
    """A sweep's worker processes and Ray tasks get the recording pickled: its scores come with it,
    of the device class they were computed for, read-only, and a new recording made from it has none."""
    rec, _ = reversing_log()
    best, pairs = sign_scores(rec)
    copy = pickle.loads(pickle.dumps(rec))
    assert copy.equals(rec) and copy is not rec
    monkeypatch.setattr(odometry_sign, "launch_sign_scores", _no_scoring)
    got = sign_scores(copy)
    np.testing.assert_array_equal(got[0], best)
    np.testing.assert_array_equal(got[1], pairs)
    # read-only as kept in the sweep's process (an unpickled array is writeable): no caller in a
    # worker can change the scores every later decision there reads
    assert not any(a.flags.writeable for a in (best, pairs, *got))
    np.testing.assert_array_equal(decide_signs(copy, 0.1).reversed, true_back())
    assert set(derived_values(copy)) == {odometry_sign.scores_key()}
    with pytest.raises(AssertionError, match="scored again"):
        sign_scores(dataclasses.replace(rec))
    with pytest.raises(AssertionError, match="scored again"):
        sign_scores(pickle.loads(pickle.dumps(reversing_log()[0])))       # nothing derived: nothing carried


def test_the_signed_recording_is_its_own_motion_recording(monkeypatch):
    rec, _ = reversing_log()
    config = FilterConfig(odometry_sign="auto")
    signed = motion_recording(rec, config)
    assert signed is not rec
    monkeypatch.setattr(odometry_sign, "launch_sign_scores", _no_scoring)
    assert motion_recording(signed, config) is signed
    assert motion_recording(rec, config) is signed


def scored_run_batch(recording, config, runs, **kw):
    """The stand-in engine, after checking that the recording it got came with the sweep's scores."""
    if odometry_sign.scores_key() not in derived_values(recording):
        raise MagslamError("the recording came without its odometry sign scores")
    return fake_run_batch(recording, config, runs, **kw)


SCORED_ENGINE = SimpleNamespace(RunSpec=FAKE_ENGINE.RunSpec, run_batch=scored_run_batch,
                                FilterConfig=FAKE_ENGINE.FilterConfig)


def _events(monkeypatch) -> list:
    """Where this process launches the scoring ("score", with the piece's scans) and builds an engine."""
    import magslam_warp.engine.batch as batch

    events = []
    launch, engine = odometry_sign.launch_sign_scores, batch.Engine

    def counted(*args, **kwargs):
        events.append(("score", args[0].shape[0]))
        return launch(*args, **kwargs)

    def built(*args, **kwargs):
        events.append(("engine", 0))
        return engine(*args, **kwargs)

    monkeypatch.setattr(odometry_sign, "launch_sign_scores", counted)
    monkeypatch.setattr(batch, "Engine", built)
    return events


def _same_scores(rec):
    """The recording's kept CPU scores equal the scores of a fresh copy scored in one process."""
    kept = derived_values(rec)[odometry_sign.scores_key()]
    fresh = sign_scores(dataclasses.replace(rec))
    np.testing.assert_array_equal(kept[0], fresh[0])
    np.testing.assert_array_equal(kept[1], fresh[1])


@pytest.mark.parametrize("cores", [1, 2])
def test_a_sweep_scores_each_recording_once_before_its_first_batch(tmp_path, monkeypatch, cores):
    """The real engine on the CPU, one run a batch: the sweep scores the recording before the first
    engine (in turn on one core; on two, in pieces in forked processes), and no engine scores again."""
    monkeypatch.setattr(runner.os, "cpu_count", lambda: cores)
    events = _events(monkeypatch)
    rec = hallway(60, hijack_at=(30,))
    small = FilterConfig(particle_count=4, hijack_particle_count=8)
    run_sources(SweepConfig(out_dir=tmp_path / "s", seeds=(0, 1), hijacks="marked", modes=("laser",), device="cpu",
                            batch_runs=1, filter=small),
                [RecordingSource("hall", "hall.txt", "text", "0" * 64)], executor=LocalExecutor(), load=lambda s: rec)
    first = events.index(("engine", 0))
    assert events.count(("engine", 0)) == 2 and all(kind == "engine" for kind, _ in events[first:])
    # in turn one launch over the log; forked only the one-step launch that loads the kernel here
    assert events[:first] == ([("score", 60)] if cores == 1 else [("score", 2)])
    _same_scores(rec)


def test_pieces_scored_in_forked_processes_are_the_scores_of_one_process():
    recs = [hallway(60, hijack_at=(30,)), reversing_log()[0], reversing_log(signed=True)[0]]
    assert runner.score_signs_forked(recs, FilterConfig(), 3)
    for rec in recs[:2]:
        _same_scores(rec)
    assert odometry_sign.scores_key() not in derived_values(recs[2])     # it has a sign: nothing scored
    assert not runner.score_signs_forked(recs, FilterConfig(), 3)              # nothing left to score


def test_worker_processes_get_the_sweeps_scores_with_the_recording(tmp_path):
    """Two CPU worker processes (spawned: nothing inherited): each batch's stand-in engine checks that
    its recording came with the scores the sweep computed before it started."""
    recs = {"a": hallway(60, hijack_at=(30,)), "b": hallway(70, hijack_at=(40,))}
    sources = [RecordingSource(n, f"{n}.txt", "text", f"{i:064d}") for i, n in enumerate(recs)]
    executor = ProcessExecutor(["cpu", "cpu"], engine=SCORED_ENGINE, inject=None)
    result = run_sources(SweepConfig(out_dir=tmp_path / "w", seeds=(0, 1, 2), hijacks="marked", modes=("laser",),
                                     device="cpu", batch_runs=1, filter=FilterConfig()),
                         sources, executor=executor, load=lambda s: recs[s.name])
    assert result.new_runs == 6 and executor.retries == 0
    for rec in recs.values():
        _same_scores(rec)
