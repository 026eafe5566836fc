"""The network alone with test-time passes (``hapose predict --passes N``): window APE, spurious
turns and time per window of the bundled model at 1, 2, 4 and 8 passes, on the stores of
``benchmarks/refine.py`` (run it first; this reuses its ``WORK``).

Run from the repository root: ``python experiments/2026-12-21-long-pairs-and-passes/passes.py WORK``.
Windows, errors and the straight-window count are the benchmark's (``_window_errors``); time is the
network's inference over the tiling windows (W, stride W - 1) divided by their number, after one
untimed warm-up pass.
"""

import sys
import time
from dataclasses import astuple
from pathlib import Path

import numpy as np
import torch

from hapose.eval.protocol import window_errors
from hapose.model import ScanSampler
from hapose.model.checkpoint import read_bundled_checkpoint
from hapose.pipelines.predict import predict_windows, read_sequence
from hapose.store import PoseStore
from hapose.trajectories import stitch_chain

PASSES = (1, 2, 4, 8)


def main() -> None:
    torch.set_num_threads(2)
    work = Path(sys.argv[1])
    ckpt = read_bundled_checkpoint()
    model, sampler, W = ckpt.load_model(), ScanSampler(ckpt.model_config), ckpt.model_config.window
    data = {"real": (work / "kitti.zarr", ["03", "05", "07"]), "sim": (work / "sim.zarr", ["00", "01", "02", "03"])}
    warm = read_sequence(PoseStore(data["real"][0]).sequence("03"), np.arange(10), sampler, num_workers=0).samples
    predict_windows(model, warm, W, W - 1)
    print("| data | stride | passes | windows | APE t (m) | APE r (rad) | straight, r > identity's | s / window |")
    print("|---|---|---|---|---|---|---|---|")
    for key, (store, names) in data.items():
        ps = PoseStore(store)
        for stride in (1, 2, 3, 4):
            acc = {p: {"errors": [], "seconds": 0.0, "windows": 0} for p in PASSES}
            for name in names:
                seq = ps.sequence(name)
                idx = np.arange(0, seq.num_scans, stride)
                gt = seq.poses_velo[idx]
                gt = np.linalg.solve(gt[0], gt)
                samples = read_sequence(seq, idx, sampler, samples=max(PASSES) // 2, num_workers=0).samples
                for p in PASSES:
                    t = time.perf_counter()
                    starts, outs = predict_windows(model, samples, W, W - 1, passes=p)
                    acc[p]["seconds"] += time.perf_counter() - t
                    acc[p]["windows"] += len(starts)
                    acc[p]["errors"] += [astuple(e) for e in window_errors(stitch_chain(len(idx), starts, outs), gt,
                                                                           seq.T_cam0_velo, W)]
            for p, a in acc.items():
                e = np.array(a["errors"])
                straight = e[:, 2] > 0
                worse = int((e[straight, 1] > e[straight, 3]).sum())
                print(f"| {key} | {stride} | {p} | {len(e)} | {e[:, 0].mean():.4f} | {e[:, 1].mean():.5f} | "
                      f"{worse} of {int(straight.sum())} | {a['seconds'] / a['windows']:.3f} |", flush=True)


if __name__ == "__main__":
    main()
