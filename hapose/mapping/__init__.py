"""Point-cloud maps from posed scans: a running voxel grid that merges scans as they come (bounded
memory on a whole drive) and a sharpness metric of the result. Pure numpy (and scipy's k-d tree);
no IO."""

from hapose.mapping.sharpness import local_plane_spread, plane_spread
from hapose.mapping.voxel_grid import VoxelGrid, max_coordinate

__all__ = ["VoxelGrid", "local_plane_spread", "max_coordinate", "plane_spread"]
