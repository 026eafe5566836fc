# The simulated drive these figures were measured on: the fixture of tests/datasets/conftest.py
# (SIM_SEED, SIM_FRAMES) at 38e70d3, i.e. simulate_drive(root, "00", 30, 28), the same drive as
# `hapose simulate ROOT --sequences 00 --frames 30 --seed 28`. The beam model (HDL-64E
# approximation) is the simulator's built-in one, written to ROOT/simulate/00.json by each run.
simulate:
  sequences: ["00"]
  frames: 30
  seed: 28
real:
  kitti: ../shared/kitti   # the 41 scans of sequences 00, 03, 05, 07
speed_benchmark:           # benchmarks/simulate.py defaults
  frames: 20
  runs: 3                  # seeds 0, 1, 2
