"""The robot's belief: log-odds occupancy voxel map, depth integration, clearance counts."""

from opal_explore.mapping.occupancy import FREE, OCCUPIED, UNKNOWN, OccupancyMap, Update

__all__ = ["FREE", "OCCUPIED", "UNKNOWN", "OccupancyMap", "Update"]
