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
  # Beyond the paper (paper.yaml keeps them off): with one vector per scan before any scan meets
  # another, this preset never read translation from the scans (a stopped car got the same 7.4 m
  # as the real windows; docs/training.md). Each point's nearest points in the previous scan
  # (offsets and point-to-plane residuals, against 1,024 points of it), pooled into the scan's
  # vector too, and a decoder of steps from the previous scan, composed along the window.
  cross_scan: previous
  cross_k: 4
  cross_points: 1024
  mean_pool: true
  decoder_steps: incremental
train:
  # 33 minutes on the 2-core machine of docs/training.md (6.4 windows/s with the validations);
  # a faster or slower machine takes --steps for its 30 minutes
  steps: 3200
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
    # translation term (m^2) is 15-50x the geodesic (rad). With beta 10 the network never turned
    # its rotation output; 30 and 100 both learn yaw (with the synthetic turns below), 30 keeping
    # more of the translation (docs/training.md: 0.90 m against 0.99 m, 0.008 rad either way, on
    # the earlier simulated set).
    beta: 30.0
  augment:
    # No frame skipping here: with strides 1 and 2 a network that reads speed poorly regresses to
    # the mixture's mean, 1.5x the stride-1 motion that validation (and a real drive) has; its
    # windows came out 1.14-1.27x too long, worse than the mean-motion guess.
    strides: [1]
    # A random yaw per window removes the forward-driving prior; worth it with a GPU's budget
    # (paper preset), not in a 30-minute CPU run.
    rotate_z: false
    # Synthetic turns on every window: scan k turned by omega * k, omega uniform in +-0.04 rad.
    # Nine windows in ten of a drive go straight, and the geodesic is an absolute (L1-like)
    # penalty: against that peak at zero the network kept answering "no turn" (yaw 0.00 on every
    # turning window after 4,000 steps with beta 10, and after 500 with beta 100 and half of the
    # windows turned). With all of them turned, its yaw follows the real turns of the held-out
    # drives (correlation 0.996 at the end of the runs in docs/training.md).
    yaw_rate: 0.04
    yaw_fraction: 1.0
    # Synthetic speed on every window: scan k's frame moved forward by v * k, v uniform in
    # +-0.5 m, so what a scene looks like no longer tells how fast the car went there. With the
    # cross-scan edges it turned a network that guessed the speed from the scene into one that
    # reads it (docs/training.md: 500-step probes, 0.906 m without it, 0.458 m with it).
    speed: 0.5
