"""Probe: does the refinement drift less over a long drive with longer pose-graph edges?

Run from the repository root after ``benchmarks/refine.py --work /work/bench`` (it reuses that
run's 2,000-scan drive): ``python experiments/2026-12-17-bundled-model/long_drive_offsets_probe.py``.
The network's trajectory seeds the refinement with pairs (1, 2), (1, 2, 4) and (1, 2, 4, 8)
apart; KITTI devkit t_rel / r_rel of each.
"""

import time

import numpy as np
import torch

from hapose.eval.metrics import kitti_segment_errors
from hapose.model.checkpoint import read_bundled_checkpoint
from hapose.pipelines.predict import InferenceEngine
from hapose.registration.refine import RefineConfig, refine_trajectory
from hapose.store import PoseStore
from hapose.trajectories import velo_to_kitti_camera

STORE = "/work/bench/long.zarr"

torch.set_num_threads(2)
engine = InferenceEngine(read_bundled_checkpoint())
seq = PoseStore(STORE).sequence("00")
idx = np.arange(seq.num_scans)
windows = int(np.ceil((len(idx) - 1) / (engine.window - 1)))
gt = velo_to_kitti_camera(seq.poses_velo, seq.T_cam0_velo)
net = engine.network_trajectory(engine.read(seq, idx, num_workers=0).samples)
for offsets in ((1, 2), (1, 2, 4), (1, 2, 4, 8)):
    t0 = time.perf_counter()
    res = refine_trajectory(lambda k: seq.scan(int(k))[:, :6], len(idx), net, RefineConfig(offsets=offsets))
    seconds = time.perf_counter() - t0
    seg = kitti_segment_errors(velo_to_kitti_camera(res.poses_velo, seq.T_cam0_velo), gt)
    print(f"{offsets}: t_rel {seg.t_rel_percent:.2f} % r_rel {seg.r_rel_deg_per_100m:.3f} deg/100m, "
          f"{seconds:.1f} s ({seconds / windows:.3f} s/window)", flush=True)
