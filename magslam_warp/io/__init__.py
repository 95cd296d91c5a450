"""magslam_warp.io."""
