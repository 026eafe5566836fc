# The drives of this record. revisit_frames.py plans routes only (no scans): sequence 00 of seeds
# 0-39 with --revisits 1, 2 and 3, each at exactly the frames its revisits need. The timed drive
# is `hapose simulate OUT --sequences 00 --frames 2000 --seed 3 --revisits 2` with the built-in
# beam model (HDL-64E approximation), written to OUT/simulate/00.json by the run.
frames_needed:
  sequence: "00"
  seeds: [0, 39]          # inclusive
  revisits: [1, 2, 3]
  gt_loops: {min_separation: 300, radius: 5.0}
timed_drive:
  sequences: ["00"]
  frames: 2000
  seed: 3
  revisits: 2
