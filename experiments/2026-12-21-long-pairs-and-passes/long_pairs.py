"""Which refinement pairs hold a long drive's drift down, and at what cost: KITTI devkit t_rel /
r_rel of ``--refine icp`` on the 2,000-scan simulated drive of ``benchmarks/refine.py`` (run it
first; this reuses its ``WORK``), seeded by the bundled network, for several ``offsets`` and
``pairs_spanning``.

Run from the repository root:
``python experiments/2026-12-21-long-pairs-and-passes/long_pairs.py WORK [N]`` (N: the first N scans).
"""

import sys
from pathlib import Path

import numpy as np
import torch

from hapose.eval.metrics import kitti_segment_errors
from hapose.model.checkpoint import read_bundled_checkpoint
from hapose.pipelines.predict import InferenceEngine
from hapose.registration.refine import RefineConfig, refine_trajectory
from hapose.store import PoseStore
from hapose.trajectories import velo_to_kitti_camera

VARIANTS = (  # (offsets, pairs_spanning); 0: a pair of every offset starts at every scan
    ((1, 2, 4, 10), 0),  # the default of 2026-12-20
    ((1, 2, 4, 10, 20), 0),
    ((1, 2, 4, 10, 20, 40), 0),
    ((1, 2, 4, 10, 20, 40), 4),  # the default since
    ((1, 2, 4, 10, 20, 40), 2),
    ((1, 2, 4, 10, 20, 40, 80), 4),
)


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
    rows = inputs.registration_rows.__getitem__
    refine_trajectory(rows, 12, net[:12], RefineConfig())  # warm-up: first calls, untimed
    print("| offsets | pairs_spanning | pairs a scan | t_rel (%) | r_rel (deg/100 m) | refinement s / window |")
    print("|---|---|---|---|---|---|")
    for offsets, spanning in VARIANTS:
        res = refine_trajectory(rows, len(idx), net, RefineConfig(offsets=offsets, pairs_spanning=spanning))
        seg = kitti_segment_errors(velo_to_kitti_camera(res.poses_velo, seq.T_cam0_velo), gt)
        print(f"| {', '.join(map(str, offsets))} | {spanning} | {len(res.pairs) / len(idx):.2f} | "
              f"{seg.t_rel_percent:.3f} | {seg.r_rel_deg_per_100m:.3f} | {res.seconds / windows:.3f} |", flush=True)


if __name__ == "__main__":
    main()
