"""Evaluation of a run against its reference: a floor below both applications (``run``, ``sweep``).

:mod:`.metrics` holds the rigid 2-D alignment, the post-hijack error curves, the hold test
(loop closed), ATE, map consistency and the default thresholds D, A, H; :mod:`.frames` moves
reference poses into a run's SLAM frame for drawing. Those two are pure NumPy: no engine, no I/O.
:mod:`.accuracy` measures the absolute trajectory error of filter runs over seeds (what
``magslam-warp eval`` prints): it runs the engine, one child process per run.
"""
