"""The simulator's depth sensor: a frame rendered from the ground truth and integrated into the
robot's map in one column sweep.

The scene is what the camera sees, the map the robot's belief; this is the one place that holds
both. :func:`render_into_map` gives the same depth frame and the same map update as
``render_depth`` followed by ``OccupancyMap.integrate``, bit for bit
(``tests/test_sweep_equivalence.py``), in about three quarters of their time: the renderer's
sweep records the map's voxels as it goes, and the map walks only the rays the sweep could not
decide (docs/decisions.md, "One sweep senses a frame").
"""

from __future__ import annotations

import numpy as np

from opal_explore.camera import CameraModel
from opal_explore.errors import OpalInputError
from opal_explore.geometry import Pose
from opal_explore.mapping.occupancy import OccupancyMap, Update
from opal_explore.sensing.raycast import cast_pose
from opal_explore.world.scene import Scene


def render_into_map(scene: Scene, camera: CameraModel, pose: Pose, omap: OccupancyMap
                    ) -> tuple[np.ndarray, Update]:
    """The depth frame ``(H, W)`` float32 seen from ``pose``, integrated into ``omap``; returns
    ``(depth, update)``. The map must lie on the scene's grid."""
    grid, mg = scene.grid, omap.grid
    if mg is not grid and (tuple(mg.shape) != tuple(grid.shape) or mg.resolution != grid.resolution
            or not np.array_equal(mg.origin_array, grid.origin_array)):
        raise OpalInputError(f"the map's grid ({tuple(mg.shape)} voxels of {mg.resolution} m "
                             f"at {mg.origin_array.tolist()}) is not the scene's")
    mark, touched = omap.frame_buffers(camera)
    _, _, _, depth, n_t = cast_pose(scene, pose, camera.unit_dirs, camera.min_range_m,
                                camera.max_range_m, camera,
                                record=(mark, touched, omap.s_hit_max(camera)))
    return depth, omap.finish_swept(camera, pose, depth, n_t)
