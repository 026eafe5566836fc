# hapose evaluate's options for the figures of this record (its defaults, with --protocol all).
# GT: ../shared/kitti_meta/poses/00.txt (4541 poses); estimates: the published ORB-SLAM2 and
# S-PTAM trajectories of KITTI 00 in ../shared/kitti_meta/estimates/.
evaluate:
  sequences: ["00"]
  protocol: all        # windows + sequence
  window: 10
  num_windows: 100
crosscheck:            # tests/eval/test_evo_crosscheck.py
  rtol: 1.0e-6         # RMSE, mean, median and max must agree with evo's to this
  rpe_delta: 1         # frames
  align: {correct_scale: false}
