"""The network alone, models side by side: window APE and spurious turns of each checkpoint at
frame strides 1-4, with 1 and 2 test-time passes (``--passes``), on the stores of
``benchmarks/refine.py`` (run it first; this reuses its ``WORK``): the real sample's 03, 05 and 07
(07 also on its own: the only real drive no model trained on) and the held-out simulated drives
of seed 2.

Run from the repository root:
``python experiments/2026-12-21-bundled-model-v2/compare.py WORK NAME=CHECKPOINT ... [KEY=STORE:SEQ,SEQ ...]``;
an argument whose value holds a ``:`` names other data to evaluate instead (the training store's
validation drives, say), the same way.
Windows, errors and the straight-window count are the benchmark's (``_window_errors``).
"""

import sys
from dataclasses import astuple
from pathlib import Path

import numpy as np
import torch

from hapose.eval.protocol import window_errors
from hapose.model import ScanSampler, read_checkpoint
from hapose.pipelines.predict import predict_windows, read_sequence
from hapose.store import PoseStore
from hapose.trajectories import stitch_chain

PASSES = (1, 2)


def main() -> None:
    torch.set_num_threads(2)
    work = Path(sys.argv[1])
    pairs = [arg.split("=", 1) for arg in sys.argv[2:]]
    models = {k: v for k, v in pairs if ":" not in v}
    data = {"real": (work / "kitti.zarr", ["03", "05", "07"]), "sim": (work / "sim.zarr", ["00", "01", "02", "03"])}
    other = {k: (Path(v.split(":")[0]), v.split(":")[1].split(",")) for k, v in pairs if ":" in v}
    data = other or data
    print("| data | stride | model | passes | windows | APE t (m) | APE r (rad) | straight, r > identity's "
          "| 07 alone t / r |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, path in models.items():
        ckpt = read_checkpoint(path)
        model, sampler, W = ckpt.load_model(), ScanSampler(ckpt.model_config), ckpt.model_config.window
        for key, (store, names) in data.items():
            ps = PoseStore(store)
            for stride in (1, 2, 3, 4):
                errors = {p: {} for p in PASSES}
                for seq_name in names:
                    seq = ps.sequence(seq_name)
                    idx = np.arange(0, seq.num_scans, stride)
                    gt = seq.poses_velo[idx]
                    gt = np.linalg.solve(gt[0], gt)
                    samples = read_sequence(seq, idx, sampler, samples=max(PASSES) // 2, num_workers=0).samples
                    for p in PASSES:
                        starts, outs = predict_windows(model, samples, W, W - 1, passes=p)
                        errors[p][seq_name] = [astuple(e) for e in window_errors(
                            stitch_chain(len(idx), starts, outs), gt, seq.T_cam0_velo, W)]
                for p, per_seq in errors.items():
                    e = np.array([row for rows in per_seq.values() for row in rows])
                    straight = e[:, 2] > 0
                    worse = int((e[straight, 1] > e[straight, 3]).sum())
                    alone = ""
                    if "07" in per_seq:
                        e7 = np.array(per_seq["07"])
                        alone = f"{e7[:, 0].mean():.4f} / {e7[:, 1].mean():.5f}"
                    print(f"| {key} | {stride} | {name} | {p} | {len(e)} | {e[:, 0].mean():.4f} | "
                          f"{e[:, 1].mean():.5f} | {worse} of {int(straight.sum())} | {alone} |", flush=True)


if __name__ == "__main__":
    main()
