"""magslam_warp.sim."""
