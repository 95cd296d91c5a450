"""Process-wide Warp settings shared by the CLI, the worker processes and the Ray tasks."""

from __future__ import annotations

import os


def quiet_warp() -> None:
    """Keep Warp's banner and per-module load lines off the terminal.

    MAGSLAM_WARP_VERBOSE=1 keeps them (useful when reporting a kernel-compilation problem). Warp
    1.19 reads ``config.log_level`` (it dropped ``config.quiet``, still set for older versions).
    """
    if os.environ.get("MAGSLAM_WARP_VERBOSE"):
        return
    try:
        import warp as wp
    except ImportError:
        return
    wp.config.quiet = True
    if hasattr(wp.config, "log_level"):
        wp.config.log_level = getattr(wp, "LOG_WARNING", 30)
