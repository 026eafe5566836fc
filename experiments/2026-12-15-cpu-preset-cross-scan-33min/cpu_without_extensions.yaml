# The cpu preset without what it adds to the paper's network (benchmarks/train.py measures both
# side by side): no cross-scan edges, max pooling only, poses decoded against the first scan.
model:
  cross_scan: none
  cross_points: 0
  mean_pool: false
  decoder_steps: absolute
train:
  augment:
    speed: 0.0
