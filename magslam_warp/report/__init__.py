"""magslam_warp.report."""
