# A training preset sized for a 2-core CPU: a step (batch 4, window 10) well under 1 s.
# Same architecture as paper.yaml, narrower and with fewer points and layers. Preprocess the
# store with the fast (KITTI) or sim (simulated drives) preset.
model:
  num_points: 256
  window: 10
  dgcnn_k: 12
  normal_lift: [16, 32]
  dgcnn_channels: [32, 32, 64]
  embed_dim: 128
  point_heads: 4
  point_layers: 1
  point_ff: 256
  scan_heads: 4
  scan_layers: 2
  scan_ff: 256
  decoder_hidden: [128, 64]
  translation_scale: 10.0  # decoder units of 10 m: windows span up to ~30 m
train:
  steps: 4000
  batch_size: 4
  lr: 0.001
  warmup_steps: 100
  # Batches of 4 make the weights jitter: the predicted scale of a window moved by up to 2x between
  # checkpoints 250 steps apart. Validation and prediction use the weights' moving average.
  ema_decay: 0.998
  num_workers: 2
  log_every: 20
  val_every: 250
  checkpoint_every: 250
  val_windows: 50
  loss:
    # The paper weighs both terms 1 (paper.yaml keeps that). At this preset's error levels the
    # translation term (m^2) outweighs the geodesic (rad) about 50x, so rotation gets 10x; the
    # measured runs (docs/training.md) used 10 and still did not learn rotation.
    beta: 10.0
  augment:
    # No frame skipping here: with strides 1 and 2 a network that reads speed poorly regresses to
    # the mixture's mean, 1.5x the stride-1 motion that validation (and a real drive) has; its
    # windows came out 1.14-1.27x too long, worse than the mean-motion guess.
    strides: [1]
    # A random yaw per window removes the forward-driving prior; worth it with a GPU's budget
    # (paper preset), not in a 30-minute CPU run.
    rotate_z: false
    # Synthetic turns (augment.yaw_rate) stay off: with half of the windows turned by up to
    # 0.05 rad a scan, 3,250 steps still predicted no yaw at all and translation got worse
    # (validation 1.48 m against 0.94-1.07 m without them, both runs with strides 1 and 2).
    yaw_rate: 0.0
