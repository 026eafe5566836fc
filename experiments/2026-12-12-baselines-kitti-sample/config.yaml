# The parameters of the runs of benchmarks/baselines.py recorded here (2026-12-12, commit de73232).
# Not a file that ran: benchmarks/baselines.py takes command-line arguments, and each baseline's
# parameters are the defaults of hapose.baselines.kissicp.KissICPConfig and
# hapose.baselines.multiway.MultiwayConfig (unchanged since 6c7fd97), written out field by field
# (run.json holds them under `parameters`). Only voxel_size differs between the multiway runs.
benchmark:                  # python benchmarks/baselines.py (its defaults)
  kitti: ../shared/kitti    # sequences 00 (frames 0-10), 03, 05, 07 (frames 0-9)
  sequences: null           # every sequence of --kitti
  window: 10
  voxel: 0.05               # the seed paper's open3d-multiway voxel
  tuned_voxels: [0.1, 0.2, 0.3, 0.5, 1.0]
  workers: 2                # open3d-multiway processes (all cores of the 2-core machine)
kiss-icp:
  voxel_size: null          # None: max_range / 100 = 1.0 m, kiss-icp's rule
  max_range: 100.0
  min_range: 0.0
  max_points_per_voxel: 20
  deskew: false
  kitti_correction: true
  correction_angle_deg: 0.205
  max_num_threads: 0        # kiss-icp chooses
  window: 10                # time-per-window accounting only
open3d-multiway:
  voxel_size: 0.05          # 0.1, 0.2, 0.3, 0.5, 1.0 in the sweep
  window: 10
  coarse_factor: 15.0       # coarse ICP correspondences up to 15 x voxel
  fine_factor: 1.5          # fine ICP correspondences up to 1.5 x voxel
  edge_prune_threshold: 0.25
  kitti_correction: false   # the seed paper did not correct
  correction_angle_deg: 0.205
# The hapose row: the cpu model of ../2026-12-12-cpu-preset-31min-sim26 (its config.yaml), on the
# sample preprocessed with the fast preset (preprocess.yaml here).
