model:
  window: 10
  sampling:
    num_points: 256
    method: random
    pool: 4
    voxel: 3.0
    max_range: null
  encoder:
    use_reflectance: false
    xyz_scale: 20.0
    normal_lift:
    - 16
    - 32
    k: 12
    channels:
    - 32
    - 32
    - 64
    embed_dim: 128
  attention:
    point_heads: 4
    point_layers: 1
    point_ff: 256
    top_s: 1
    scan_heads: 4
    scan_layers: 2
    scan_ff: 256
    scan_attention: masked
    dropout: 0.0
  decoder:
    hidden:
    - 128
    - 64
    rotation: 6d
    translation_scale: 10.0
  extensions:
    cross_scan:
      reference: previous
      k: 4
      channels: 32
      scale: 2.0
      reference_points: 1024
    mean_pool: true
    decoder_steps: incremental
    decoder_difference: null
    first_graph: features
    encoder_norm: group
train:
  steps: 9000
  batch_size: 4
  lr: 0.001
  weight_decay: 0.0001
  warmup_steps: 100
  min_lr_ratio: 0.05
  grad_clip: 1.0
  ema_decay: 0.998
  amp: true
  seed: 0
  num_workers: 2
  log_every: 20
  val_every: 500
  checkpoint_every: 250
  val_sequences:
  - '90'
  - '91'
  - '92'
  - '93'
  train_sequences: null
  val_windows: 50
  augment:
    strides:
    - 1
    - 1
    - 2
    - 3
    - 4
    rotate_z: false
    reverse: 0.0
    speed: 0.5
    speed_fraction: 1.0
    yaw_rate: 0.04
    yaw_fraction: 1.0
    mirror: 0.5
  loss:
    alpha: 1.0
    beta: 100.0
    pairs: all
    clamping: 0.999999
  device: auto
