"""magslam_warp.sweep."""
