"""Ablation on the benchmark's long simulated drive: what each change of 2026-12-20 does to drift.

Run from the repository root after ``benchmarks/refine.py --work WORK`` (it reuses that run's
2,000-scan drive and store): ``python experiments/2026-12-20-refine-ground/long_drive_ablation.py WORK [N]``
(N: the first N scans only).
The bundled network's trajectory seeds the refinement; KITTI devkit t_rel / r_rel of each variant:
the scans with or without the store's ground, pairs (1, 2) or the default (1, 2, 4, 10), ICP's
stopping tolerance 1e-6 (before) or the default 1e-4, and
ICP's transforms as Open3D returns them (the graph started from their chain, as before the fix) or
projected onto SE(3).
"""

import sys
import time
from pathlib import Path

import numpy as np
import torch

import hapose.registration.icp as icp
import hapose.registration.pose_graph as pose_graph
from hapose.eval.metrics import kitti_segment_errors
from hapose.model.checkpoint import read_bundled_checkpoint
from hapose.pipelines.predict import InferenceEngine
from hapose.registration.refine import RefineConfig, refine_trajectory
from hapose.store import PoseStore
from hapose.trajectories import velo_to_kitti_camera


def as_returned(T):
    """Open3D's transform as it is (before ``nearest_rigid``)."""
    return np.array(T, dtype=np.float64)


def main() -> None:
    torch.set_num_threads(2)
    store = str(Path(sys.argv[1]) / "long.zarr")
    ps = PoseStore(store)
    seq = ps.sequence("00")
    idx = np.arange(int(sys.argv[2]) if len(sys.argv) > 2 else seq.num_scans)
    windows = int(np.ceil((len(idx) - 1) / 9))
    gt = velo_to_kitti_camera(seq.poses_velo[idx], seq.T_cam0_velo)
    engine = InferenceEngine(read_bundled_checkpoint())
    inputs = engine.read(seq, idx, registration_channels=ps.channels, num_workers=0)
    net = engine.network_trajectory(inputs.samples)
    with_ground = inputs.registration_rows.__getitem__
    without = lambda k: seq.scan(int(k))[:, :6]  # noqa: E731
    rigid = icp.nearest_rigid, pose_graph.nearest_rigid
    print("| ground | offsets | ICP tolerance | SE(3) projection | t_rel (%) | r_rel (deg/100 m) | s / window |")
    print("|---|---|---|---|---|---|---|")
    default = RefineConfig()
    for ground, offsets, tolerance, fixed in (
            (False, (1, 2), 1e-6, False),  # the refinement of 2026-12-17
            (False, (1, 2), 1e-6, True),
            (True, (1, 2), 1e-6, True),
            (True, default.offsets, 1e-6, True),
            (True, default.offsets, default.tolerance, False),
            (True, default.offsets, default.tolerance, True)):  # today's default
        icp.nearest_rigid, pose_graph.nearest_rigid = rigid if fixed else (as_returned, as_returned)
        t0 = time.perf_counter()
        res = refine_trajectory(with_ground if ground else without, len(idx), net,
                                RefineConfig(offsets=offsets, tolerance=tolerance))
        seconds = time.perf_counter() - t0
        seg = kitti_segment_errors(velo_to_kitti_camera(res.poses_velo, seq.T_cam0_velo), gt)
        print(f"| {'yes' if ground else 'no'} | {offsets} | {tolerance:g} | {'yes' if fixed else 'no'} | "
              f"{seg.t_rel_percent:.3f} | {seg.r_rel_deg_per_100m:.3f} | {seconds / windows:.3f} |", flush=True)
    icp.nearest_rigid, pose_graph.nearest_rigid = rigid


if __name__ == "__main__":
    main()
