# The paper's network at the cpu preset's sizes: cpu.yaml without its extensions (no cross-scan
# edges, max pooling only, poses decoded against the first scan, no synthetic speed). For
# measuring what the extensions add, side by side (benchmarks/train.py), and for a paper-faithful
# model on a CPU. Options: docs/training.md.
model:
  window: 10
  sampling:
    num_points: 256
  encoder:
    normal_lift: [16, 32]
    k: 12
    channels: [32, 32, 64]
    embed_dim: 128
  attention:
    point_heads: 4
    point_layers: 1
    point_ff: 256
    scan_heads: 4
    scan_layers: 2
    scan_ff: 256
  decoder:
    hidden: [128, 64]
    translation_scale: 10.0  # decoder units of 10 m: windows span tens of metres
train:
  steps: 3200
  batch_size: 4
  lr: 0.001
  warmup_steps: 100
  ema_decay: 0.998  # validation and prediction use the weights' moving average
  num_workers: 2
  log_every: 20
  val_every: 250
  checkpoint_every: 250
  val_windows: 50
  loss:
    beta: 30.0  # as cpu.yaml: a larger rotation weight than the paper's 1
  augment:
    strides: [1]
    rotate_z: false
    yaw_rate: 0.04  # synthetic turns on every window, as cpu.yaml
    yaw_fraction: 1.0
