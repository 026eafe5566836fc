# The fast preset without KITTI's vertical-angle correction, for drives in the KITTI layout that
# are not KITTI's own recordings. Drives hapose simulate wrote need it no more: they are left
# uncorrected under any preset (docs/simulate.md), so fast stores them with the same points.
preprocess:
  crop:
    min_range: 2.5
    max_range: 80.0
  correction:
    kitti_vertical_angle: false
  voxel:
    size: 0.4
  ground:
    enabled: true
    distance_threshold: 0.15
    num_iterations: 200
    # removed ground kept beside the points for --refine icp (not seen by the network)
    keep_points: 4096
  normals:
    radius: 1.5
    max_nn: 20
  padding:
    max_points: 8192
    min_points: 256
  store:
    scans_per_shard: 4
