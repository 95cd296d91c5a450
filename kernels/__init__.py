"""Warp kernels of magslam-warp, installed as ``magslam_warp.kernels``.

Each module holds pure ``@wp.func`` / ``@wp.kernel`` code and one thin ``launch_*`` wrapper per
kernel; arrays have the run as their first axis.
"""
