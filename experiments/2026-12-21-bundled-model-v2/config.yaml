# The candidate second bundled model's run: the first's recipe (experiments/2026-12-17-bundled-model:
# the cpu preset, strides 1-4 with stride 1 twice as often, rotation weighted 100) trained
# 9,000 steps instead of 6,000, with half the windows mirrored left to right. Used as
#   hapose train WORK/train.zarr WORK/run --preset cpu --config THIS --val-sequences 90,91,92,93
train:
  steps: 9000
  val_every: 500
  checkpoint_every: 250
  loss:
    beta: 100.0
  augment:
    strides: [1, 1, 2, 3, 4]
    mirror: 0.5
