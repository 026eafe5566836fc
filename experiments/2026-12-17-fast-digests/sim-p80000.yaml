preprocess:
  correction:
    kitti_vertical_angle: false
  crop:
    max_range: 80.0
    min_range: 2.5
  ground:
    distance_threshold: 0.15
    enabled: true
    num_iterations: 200
  normals:
    max_nn: 20
    radius: 1.5
  padding:
    max_points: 80000
    min_points: 256
  store:
    scans_per_shard: 4
  voxel:
    size: 0.4
