# Reconstructed from the probe table of docs/training.md (2026-12-13): what this probe changed
# over the cpu preset of ../config.yaml, in the flat schema of that time. The files
# that ran were not committed.
model:
  xyz_scale: 4.0
