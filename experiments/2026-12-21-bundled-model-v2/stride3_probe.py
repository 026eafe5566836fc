"""Probe: the refinement's rotation on the real windows at strides 1, 3 and 4 under four
settings (the default; offset 3 added to the pairs; the far pairs' correspondence distance 1.0 m
instead of 0.5; 60 ICP iterations at tolerance 1e-6), seeded by the bundled model, on the store of
``benchmarks/refine.py`` (run it first). Prints, per stride and setting, the mean window APE
(t m, r rad) and each window's rotation (03, 05, 07).

Run from the repository root: ``python experiments/2026-12-21-bundled-model-v2/stride3_probe.py WORK``.
"""

import sys
from dataclasses import astuple
from pathlib import Path

import numpy as np
import torch

from hapose.eval.protocol import window_errors
from hapose.model.checkpoint import read_bundled_checkpoint
from hapose.pipelines.predict import InferenceEngine
from hapose.registration.refine import RefineConfig
from hapose.store import PoseStore

VARIANTS = {"default": {}, "offsets+3": {"offsets": (1, 2, 3, 4, 10, 20, 40)}, "far1.0": {"far_distance": 1.0},
            "iters60": {"max_iterations": 60, "tolerance": 1e-6}}


def main() -> None:
    torch.set_num_threads(1)
    engine = InferenceEngine(read_bundled_checkpoint())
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
                inputs = engine.read(seq, idx, registration_channels=ps.channels, num_workers=0)
                net = engine.network_trajectory(inputs.samples)
                res = engine.refine(inputs.registration_rows, net, config=RefineConfig(threads=1, **update))
                rows += [astuple(e) for e in window_errors(res.poses_velo, gt, seq.T_cam0_velo, engine.window)]
            e = np.array(rows)
            print(stride, name, f"{e[:, 0].mean():.4f} {e[:, 1].mean():.5f}", np.round(e[:, 1], 5), flush=True)


if __name__ == "__main__":
    main()
