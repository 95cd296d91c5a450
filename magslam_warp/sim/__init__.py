"""Simulator of the paper's experiments: repetitive hallways, building steel, laser + magnetometer.

```python
from magslam_warp.sim import simulate, world_map, WORLDS
rec = simulate("hallway-elevator", seed=3)          # Recording, pose_kind="ground_truth", mag in uT
occ, (ox, oy) = world_map("hallway-elevator", 3, 0.05)
```

Modules: :mod:`.worlds` (floor plans and routes), :mod:`.magnetic` (earth's field + steel),
:mod:`.sensors` (laser ray casting, magnetometer, odometry noise), :mod:`.trajectory` (path
following), :mod:`.simulator` (putting it together), :mod:`.groundtruth` (occupancy grid).
"""

from __future__ import annotations

from types import MappingProxyType

import numpy as np

from magslam_warp.sim.groundtruth import rasterize
from magslam_warp.sim.simulator import SimConfig, Simulation, make_world, run_simulation, simulate

WORLDS = MappingProxyType({
    "hallway": "straight 40 m corridor with doors, trash cans, benches and cabinets every 5 m; "
               "driven to the end and back, no hijack",
    "hallway-elevator": "the paper's Fig. 4: 45 m repetitive corridor driven left to right, a HIJACK, then "
                        "segment 2 from an unknown place of the mapped hallway into a 5 m x 5 m elevator lobby",
    "office-loop": "20 m x 12 m rectangular loop of 2 m corridors around six rooms, driven once round, no hijack",
})
"""Names of the simulated worlds, each with a one-line description."""


def world_map(world: str, seed: int, cell_size: float, **world_options) -> tuple[np.ndarray, tuple[float, float]]:
    """Ground-truth occupancy of ``world`` (as :func:`simulate` builds it for ``seed``).

    Args:
        world: A name in :data:`WORLDS`.
        seed: The seed given to :func:`simulate` (the geometry does not depend on it today).
        cell_size: Cell edge [m].
        **world_options: The world options given to :func:`simulate` (``length``, ...).

    Returns:
        ``(occupancy, origin_xy)``: bool (H, W), row = y index, column = x index; origin_xy [m]
        is the corner of cell (0, 0). See :func:`magslam_warp.sim.groundtruth.rasterize`.
    """
    return rasterize(make_world(world, seed, **world_options), cell_size)


__all__ = ["WORLDS", "SimConfig", "Simulation", "run_simulation", "simulate", "world_map"]
