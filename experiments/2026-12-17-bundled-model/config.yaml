# The bundled model's run: the cpu preset (model unchanged) trained longer, over frame strides
# 1-4 (stride 1 drawn twice as often), with rotation weighted 100 instead of 30 (strides enlarge
# the translation errors, and a run with 30 had not started to turn by step 1,500). Used as
#   hapose train WORK/train.zarr WORK/run --preset cpu --config THIS --val-sequences 90,91,92,93
train:
  steps: 6000
  val_every: 500
  checkpoint_every: 250
  loss:
    beta: 100.0
  augment:
    strides: [1, 1, 2, 3, 4]
