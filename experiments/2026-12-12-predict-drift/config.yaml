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
  num_workers: 2
  log_every: 20
  val_every: 250
  checkpoint_every: 250
  val_windows: 50
  augment:
    strides: [1, 2]
    # A random yaw per window removes the forward-driving prior; worth it with a GPU's budget
    # (paper preset), not in a 30-minute CPU run.
    rotate_z: false
