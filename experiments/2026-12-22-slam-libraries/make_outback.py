"""An out-and-back drive from a simulated one: its scans 0..299, a stop (299 twice more), then
298..0, so the second half revisits the first (KITTI layout, scans as symlinks, GT reordered).

The revisited scans are the very same files, so a closure here is a best case: it tests the
machinery (map_closures' candidates, kiss-slam's check, its pose graph), not place recognition.

Usage: python make_outback.py SRC_ROOT DST_ROOT   (e.g. /tmp/slam-sim /tmp/slam-loop)
"""

import shutil
import sys
from pathlib import Path

import numpy as np

src, dst = Path(sys.argv[1]), Path(sys.argv[2])
seq_src, seq_dst = src / "sequences" / "00", dst / "sequences" / "00"
(seq_dst / "velodyne").mkdir(parents=True)
(dst / "poses").mkdir(parents=True)
n = len(list((seq_src / "velodyne").glob("*.bin")))
order = list(range(n)) + [n - 1, n - 1] + list(range(n - 2, -1, -1))
for k, i in enumerate(order):
    (seq_dst / "velodyne" / f"{k:06d}.bin").symlink_to(seq_src / "velodyne" / f"{i:06d}.bin")
np.savetxt(dst / "poses" / "00.txt", np.loadtxt(src / "poses" / "00.txt")[order], fmt="%.16e")
np.savetxt(seq_dst / "times.txt", np.arange(len(order)) * 0.1, fmt="%.6e")
shutil.copy(seq_src / "calib.txt", seq_dst / "calib.txt")
print(f"{len(order)} scans -> {dst}")
