"""magslam-warp: batched particle-filter SLAM with local magnetic anomalies, on NVIDIA Warp.

Reproduces and scales Zhang & Martin, "Robotic mapping assisted by local magnetic field
anomalies": occupancy-grid particle-filter SLAM from laser scans and odometry, with the planar
magnetic magnitude sqrt(Bx^2 + By^2) overlaid as a second map and used in the particle weights,
and relocalization after a hijack.
"""

from magslam_warp.errors import MagslamError
from magslam_warp.recording import Recording

__version__ = "0.1.0"

__all__ = ["MagslamError", "Recording", "__version__"]
