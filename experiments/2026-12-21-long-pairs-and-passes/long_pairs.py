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

sys.path.insert(0, "benchmarks")
import refine as bench  # noqa: E402 (benchmarks/refine.py)

from hapose.eval.metrics import kitti_segment_errors  # noqa: E402
from hapose.model import ScanSampler, load_model  # noqa: E402
from hapose.model.checkpoint import model_config, read_bundled_checkpoint  # noqa: E402
from hapose.pipelines.predict import stored_rows  # noqa: E402
from hapose.registration.refine import RefineConfig, refine_trajectory  # noqa: E402
from hapose.store import PoseStore  # noqa: E402
from hapose.trajectories import velo_to_kitti_camera  # noqa: E402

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
    ckpt = read_bundled_checkpoint()[0]
    mcfg = model_config(ckpt)
    net, _ = bench.Runner(load_model(ckpt), ScanSampler(mcfg), mcfg.window).network(store, "00", idx)
    rows = stored_rows(seq, ps.channels, idx)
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
