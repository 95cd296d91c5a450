"""Output writers: ROS map_server maps (PGM + YAML), TUM trajectories, Foxglove MCAP files.

Each module reads and writes one format; every writer goes through
:func:`magslam_warp.atomic.atomic_write`, every malformed input raises
:class:`magslam_warp.errors.MagslamError` naming the file and the place in it.
"""

from magslam_warp.writers.rosmap import read_ros_map, write_ros_map, logodds_to_trinary
from magslam_warp.writers.tum import read_tum, write_tum, yaw_to_quaternion, quaternion_to_yaw

__all__ = [
    "read_ros_map", "write_ros_map", "logodds_to_trinary",
    "read_tum", "write_tum", "yaw_to_quaternion", "quaternion_to_yaw",
]
