"""Scan-to-scan scores of a step's odometry move and of the same move driven backwards.

Some odometry has no sign: a driver that reports the wheel speed's magnitude (gazebo's diff-drive
plugin computes ``v = sqrt(dx^2 + dy^2) / dt``), or a log rebuilt from such speeds, moves forward
when the robot reverses. freiburg-079's never moves backwards (0 of 4791 steps) while its reference
and its laser reverse in 168 (BENCHMARKS.md, *Odometry without a sign*). Where that is so, the
sign of each step's translation is unknown and the laser decides it
(:mod:`magslam_warp.engine.odometry_sign`): this kernel scores the step's two hypotheses, the
logged increment ``(dx, dy, dyaw)`` and the reversed ``(-dx, -dy, dyaw)``, by how well the step's
scan and the previous one agree under each.

The agreement is projective, as a beam model compares a scan with a prediction (Thrun, Burgard & Fox,
*Probabilistic Robotics*, 6.3): each valid reading of one scan is moved into the other scan's laser
frame by the hypothesis' pose, and its range ``rho`` is compared with the other scan's readings at
that bearing: the two beams either side of it, and the range interpolated between them (where both
are valid: a surface between two beams); the term is ``exp(-e^2 / (2 sigma^2))`` for the smallest
difference ``e``. Both directions are summed (the previous scan into this one and this one into the
previous), so the score is symmetric in the two scans. Each hypothesis is
scored over a small window of poses (the odometry's own error: a few hundredths of a radian in
heading, optionally a few centimetres along the move), one thread per (step, hypothesis, window
pose), every beam of both scans in a loop: O(beams) a pose, no nearest-neighbour search. The host
keeps each hypothesis' best pose.

The beam angles are taken as evenly spaced from ``angle_min`` by ``angle_step`` (what every scanning
laser writes); a reading is valid when finite, above ``range_min`` and below ``range_max``.
"""

from __future__ import annotations

import warp as wp


@wp.func
def projective_agreement(ranges: wp.array2d(dtype=wp.float32), src: int, dst: int, tx: float, ty: float,
                         th: float, angle_min: float, angle_step: float, range_min: float, range_max: float,
                         laser_offset: float, sigma: float) -> float:
    """Sum over the valid readings of scan ``src`` of their agreement with scan ``dst``, whose robot
    pose in ``src``'s robot frame is (tx, ty, th)."""
    beams = ranges.shape[1]
    c = wp.cos(th)
    s = wp.sin(th)
    total = float(0.0)
    for i in range(beams):
        r = ranges[src, i]
        if not (r > range_min and r < range_max):       # NaN fails both
            continue
        a = angle_min + float(i) * angle_step
        px = laser_offset + r * wp.cos(a) - tx
        py = r * wp.sin(a) - ty
        qx = c * px + s * py - laser_offset
        qy = -s * px + c * py
        rho = wp.sqrt(qx * qx + qy * qy)
        f = (wp.atan2(qy, qx) - angle_min) / angle_step
        j = int(wp.floor(f))
        if j < 0 or j + 1 >= beams:
            continue
        r0 = ranges[dst, j]
        r1 = ranges[dst, j + 1]
        ok0 = r0 > range_min and r0 < range_max
        ok1 = r1 > range_min and r1 < range_max
        best = float(1.0e30)
        if ok0:
            best = wp.abs(rho - r0)
        if ok1:
            best = wp.min(best, wp.abs(rho - r1))
        if ok0 and ok1:
            w = f - float(j)
            best = wp.min(best, wp.abs(rho - ((1.0 - w) * r0 + w * r1)))
        if best < 1.0e29:
            total += wp.exp(-0.5 * (best / sigma) * (best / sigma))
    return total


@wp.kernel(enable_backward=False)
def sign_scores_kernel(ranges: wp.array2d(dtype=wp.float32), increments: wp.array2d(dtype=wp.float32),
                       turns: wp.array(dtype=wp.float32), shifts: wp.array(dtype=wp.float32), angle_min: float,
                       angle_step: float, range_min: float, range_max: float, laser_offset: float, sigma: float,
                       scores: wp.array3d(dtype=wp.float32)):
    step, hypothesis, pose = wp.tid()
    if step == 0:
        scores[step, hypothesis, pose] = 0.0
        return
    sign = float(1.0)
    if hypothesis == 1:
        sign = -1.0
    dx = sign * increments[step, 0]
    dy = sign * increments[step, 1]
    length = wp.sqrt(dx * dx + dy * dy)
    ux = float(1.0)
    uy = float(0.0)
    if length > 0.0:
        ux = dx / length
        uy = dy / length
    n_shift = shifts.shape[0]
    shift = shifts[pose % n_shift]
    tx = dx + shift * ux
    ty = dy + shift * uy
    th = increments[step, 2] + turns[pose / n_shift]
    # the inverse pose: the previous scan's robot pose in this scan's robot frame
    c = wp.cos(th)
    s = wp.sin(th)
    ix = -(c * tx + s * ty)
    iy = -(-s * tx + c * ty)
    forward = projective_agreement(ranges, step - 1, step, tx, ty, th, angle_min, angle_step, range_min,
                                   range_max, laser_offset, sigma)
    backward = projective_agreement(ranges, step, step - 1, ix, iy, -th, angle_min, angle_step, range_min,
                                    range_max, laser_offset, sigma)
    scores[step, hypothesis, pose] = forward + backward


def launch_sign_scores(ranges, increments, turns, shifts, scores, *, angle_min: float, angle_step: float,
                       range_min: float, range_max: float, laser_offset: float, sigma: float, device) -> None:
    """Score every step's logged and reversed odometry move against its scan pair.

    Args:
        ranges: Ranges [m] per step and beam, (steps, beams) float32 (NaN: a dropout).
        increments: The odometry's increment into each step (dx [m], dy [m] in the previous robot
            frame, dyaw [rad]), (steps, 3) float32; row 0 is not read.
        turns: The window's heading offsets [rad] added to ``dyaw``, (turns,) float32.
        shifts: The window's offsets [m] along the (signed) move, (shifts,) float32.
        scores: Out, (steps, 2, turns * shifts) float32: hypothesis 0 the logged move, 1 the
            reversed one; window pose ``p`` is turn ``p // shifts``, shift ``p % shifts``; step 0: 0.
        angle_min: Angle of beam 0 [rad]; beam ``i`` points at ``angle_min + i * angle_step``.
        angle_step: Spacing of the beams [rad], > 0.
        range_min, range_max: A reading is valid when strictly between them [m].
        laser_offset: The laser's position ahead of the robot's centre [m].
        sigma: The range noise [m]: the width of the agreement term.
    """
    wp.launch(sign_scores_kernel, dim=scores.shape, device=device,
              inputs=[ranges, increments, turns, shifts, float(angle_min), float(angle_step), float(range_min),
                      float(range_max), float(laser_offset), float(sigma), scores])
