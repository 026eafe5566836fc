# Reconstructed from the cross-scan probe table of docs/training.md (2026-12-15): the cpu preset
# of ../config.yaml without synthetic speed (flat schema of that time). Not a committed file.
train:
  augment:
    speed: 0.0
