# A training preset sized for a 2-core CPU (batch 4, window 10): the paper's network, narrower,
# with fewer points and layers, plus three extensions beyond the paper (cpu-paper.yaml is the same
# sizes without them). Preprocess the store with the fast (KITTI) or sim (simulated drives) preset.
# Options: docs/training.md; the current measured run: experiments/README.md.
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
  extensions:
    # Each point's 4 nearest points in the previous scan (offsets and point-to-plane residuals,
    # looked up in a denser 1,024-point sampling of that scan), also pooled into the scan's
    # vector: without them a scan's points meet no other scan's before max pooling, and a small
    # network reads the scene rather than the motion between scans.
    cross_scan:
      reference: previous
      k: 4
      reference_points: 1024
    # The mean over the points beside top-S (a least-squares fit of residuals is a sum).
    mean_pool: true
    # The decoder maps (scan k, scan k - 1) to the step between them; poses are their products.
    decoder_steps: incremental
train:
  steps: 3200  # a faster or slower machine takes --steps for the time it has
  batch_size: 4
  lr: 0.001
  warmup_steps: 100
  # Batches of 4 make the weights jitter from step to step; validation and prediction use the
  # weights' moving average.
  ema_decay: 0.998
  num_workers: 2
  log_every: 20
  val_every: 250
  checkpoint_every: 250
  val_windows: 50
  loss:
    # The paper weighs both terms 1 (paper.yaml keeps that). At CPU-sized error levels the
    # translation term (m^2) dwarfs the geodesic (rad); a larger rotation weight keeps the
    # network learning to turn.
    beta: 30.0
  augment:
    # No frame skipping: a network that reads speed poorly regresses to the mixture's mean speed,
    # longer than the stride-1 motion that validation and real drives have.
    strides: [1]
    # A random yaw per window removes the forward-driving prior; worth it with a GPU's budget
    # (paper preset), not in a short CPU run.
    rotate_z: false
    # Synthetic turns on every window (scan k turned by omega * k, omega uniform in +-0.04 rad):
    # most windows of a drive go straight, and against that peak at zero the geodesic's L1-like
    # penalty makes "no turn" the answer.
    yaw_rate: 0.04
    yaw_fraction: 1.0
    # Synthetic speed on every window (scan k's frame moved forward by v * k, v uniform in
    # +-0.5 m), so what a scene looks like no longer tells how fast the car went there.
    speed: 0.5
