"""Probe: the refinement's rotation on the real windows at strides 1, 3 and 4 under four
settings (the default; offset 3 added to the pairs; the far pairs' correspondence distance 1.0 m
instead of 0.5; 60 ICP iterations at tolerance 1e-6), seeded by the bundled model, on the store of
``benchmarks/refine.py`` (run it first). Prints, per stride and setting, the mean window APE
(t m, r rad) and each window's rotation (03, 05, 07).

Run from the repository root: ``python experiments/2026-12-21-bundled-model-v2/stride3_probe.py WORK``.
"""

import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, "benchmarks")
import refine as bench  # noqa: E402 (benchmarks/refine.py)

from hapose.model import ScanSampler, load_model  # noqa: E402
from hapose.model.checkpoint import model_config, read_bundled_checkpoint  # noqa: E402
from hapose.pipelines.predict import stored_rows  # noqa: E402
from hapose.registration.refine import RefineConfig, refine_trajectory  # noqa: E402
from hapose.store import PoseStore  # noqa: E402

VARIANTS = {"default": {}, "offsets+3": {"offsets": (1, 2, 3, 4, 10, 20, 40)}, "far1.0": {"far_distance": 1.0},
            "iters60": {"max_iterations": 60, "tolerance": 1e-6}}


def main() -> None:
    torch.set_num_threads(1)
    ckpt = read_bundled_checkpoint()[0]
    mcfg = model_config(ckpt)
    run = bench.Runner(load_model(ckpt), ScanSampler(mcfg), mcfg.window)
    store = Path(sys.argv[1]) / "kitti.zarr"
    ps = PoseStore(store)
    for stride in (1, 3, 4):
        for name, update in VARIANTS.items():
            rows = []
            for seq_name in ("03", "05", "07"):
                seq = ps.sequence(seq_name)
                idx = np.arange(0, seq.num_scans, stride)
                gt = seq.poses_velo[idx]
                gt = np.linalg.solve(gt[0], gt)
                net, _ = run.network(store, seq_name, idx)
                res = refine_trajectory(stored_rows(seq, ps.channels, idx), len(idx), net,
                                        RefineConfig(threads=1, **update), seed="poses")
                rows += bench._window_errors(res.poses_velo, gt, seq.T_cam0_velo, run.window)
            e = np.array(rows)
            print(stride, name, f"{e[:, 0].mean():.4f} {e[:, 1].mean():.5f}", np.round(e[:, 1], 5), flush=True)


if __name__ == "__main__":
    main()
