"""magslam_warp.engine."""
