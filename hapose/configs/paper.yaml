# The seed paper's preprocessing (Melbouci and Nashashibi): voxel 0.05 m, RANSAC ground removal,
# normals. About 70k points survive per KITTI scan (63k-75k measured on ../shared/kitti).
preprocess:
  crop:
    min_range: 0.0
    max_range: null
  correction:
    kitti_vertical_angle: false
  voxel:
    size: 0.05
  ground:
    enabled: true
    distance_threshold: 0.05
    ransac_n: 3
    num_iterations: 1000
    max_height: -1.0
    max_tilt_deg: 10.0
    max_candidates: 10000
    # removed ground kept beside the points for --refine icp (not seen by the network)
    keep_points: 16384
  normals:
    radius: 0.5
    max_nn: 30
    # the same normals as the default method, open3d, about 1.5x faster here (docs/store.md)
    method: open3d-zorder
  padding:
    max_points: 80000
    # a scan left with fewer points is an error, or missing with --skip-bad-scans (docs/store.md)
    min_points: 256
    seed: 0
  store:
    scans_per_shard: 16
    codec: zstd
    level: 3

# The network and trainer at the seed paper's sizes: 1024 points per scan, window 10, 4 heads x 4
# layers in both attention stages. The paper does not list its DGCNN widths; these are DGCNN's own
# (Wang et al. 2019: EdgeConv 64-64-128-256, k=20). Meant for a GPU.
model:
  window: 10
  sampling:
    num_points: 1024
    method: random
  encoder:
    use_reflectance: false
    xyz_scale: 20.0
    normal_lift: [32, 64]
    k: 20
    channels: [64, 64, 128, 256]
    embed_dim: 256
  attention:
    point_heads: 4
    point_layers: 4
    point_ff: 512
    top_s: 1
    scan_heads: 4
    scan_layers: 4
    scan_ff: 512
    scan_attention: masked
    dropout: 0.0
  decoder:
    hidden: [256, 128]
    rotation: 6d
    translation_scale: 1.0
  # no extensions: the paper's network
train:
  steps: 100000
  batch_size: 8
  lr: 0.0003
  weight_decay: 0.0001
  warmup_steps: 1000
  min_lr_ratio: 0.05
  grad_clip: 1.0
  amp: true
  seed: 0
  num_workers: 4
  log_every: 20
  val_every: 1000
  checkpoint_every: 1000
  val_windows: 100
  augment:
    strides: [1, 2, 3]
    rotate_z: true
  # The paper's weights (the cpu preset weighs rotation more, and turns its windows: see its
  # comments and docs/training.md).
  loss:
    alpha: 1.0
    beta: 1.0
    pairs: all
