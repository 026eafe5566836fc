"""Do the synthetic turns on every training window cause the spurious yaw? Two fine-tunes of the
same checkpoint, side by side, that differ only in ``train.augment.yaw_fraction``.

Each arm warm-starts from CHECKPOINT and trains STEPS steps of 4 random windows of the bundled
recipe's training drives (real 00, 03 and 05, simulated 10-69), with the checkpoint's own
augmentations (frame strides, synthetic speed, mirroring, synthetic turns at up to 0.04 rad a
scan) except the share of windows given a synthetic turn: 1.0 (the recipe's: every window) in one
arm, FRACTION in the other. Both draw the same windows (data seed 0) and use Adam, the learning rate
warmed up over 100 steps to 1e-4 (the recipe's peak is 1e-3, its last 5e-5) and then cosine to 0,
gradients clipped to norm 1, rotation weighted 100. The raw weights at
the end are scored as ``straight_yaw.py`` scores a checkpoint (windows cut from the drive's chained
trajectory, one pass, stride 1): the mean window APE, and over the straight windows the median
rotation error of the network and of the identity, the windows the network is worse than the
identity on, and the median |yaw| error of the last scan. The checkpoint itself is scored too.

Run from the repository root:
``python experiments/2026-12-21-spurious-yaw/turns_probe.py CHECKPOINT TRAIN_STORE BENCH_DIR STEPS FRACTION``
"""

import sys
import time
from pathlib import Path

import numpy as np
import torch

# python puts this script's folder first on sys.path: its neighbours import as modules
from memorise import train_step
from straight_yaw import window_rows

from hapose.model import ScanSampler, read_checkpoint
from hapose.pipelines.train import WindowDataset
from hapose.pipelines.train.config import AugmentConfig
from hapose.pipelines.train.data import collate

TRAIN = ["00", "03", "05", *[str(i) for i in range(10, 70)]]


def score(model, mcfg, data: dict) -> str:
    model.eval()
    cells = []
    for store, names in data.values():
        rows = window_rows(model, ScanSampler(mcfg), mcfg.window, store, names)
        st = [r for r in rows if r["straight"]]
        net = np.array([r["network_r"] for r in st])
        ident = np.array([r["identity_r"] for r in st])
        yaw = np.median([abs(r["err_last"][2]) for r in st])
        cells.append(f"{np.mean([r['network_t'] for r in rows]):.3f} / {np.mean([r['network_r'] for r in rows]):.4f} "
                     f"| {np.median(net):.4f} / {np.median(ident):.4f}, {int((net > ident).sum())} of {len(st)} "
                     f"| {yaw:.4f}")
    return " | ".join(cells)


def main() -> None:
    ckpt_path, train_store, bench, steps, fraction = sys.argv[1], sys.argv[2], Path(sys.argv[3]), int(sys.argv[4]), \
        float(sys.argv[5])
    torch.set_num_threads(2)
    ckpt = read_checkpoint(ckpt_path)
    mcfg = ckpt.model_config
    recipe = AugmentConfig.model_validate(ckpt.config["train"]["augment"])
    data = {"held-out towns": (str(bench / "sim.zarr"), ["00", "01", "02", "03"]),
            "trained-on towns": (train_store, [str(i) for i in range(10, 20)]),
            "real 03/05/07": (str(bench / "kitti.zarr"), ["03", "05", "07"])}
    header = " | ".join(f"{k}: APE t / r | straight r net / identity, worse | yaw" for k in data)
    print(f"| arm | {header} |", flush=True)
    print(f"| {Path(ckpt_path).name} | {score(ckpt.load_model(), mcfg, data)} |", flush=True)
    for frac in (1.0, fraction):
        torch.manual_seed(0)
        model = ckpt.load_model()
        aug = recipe.model_copy(update={"yaw_fraction": frac})
        ds = WindowDataset(train_store, TRAIN, mcfg, augment=aug, length=steps * 4, seed=0)
        opt = torch.optim.Adam(model.parameters(), lr=1e-4)
        sched = torch.optim.lr_scheduler.LambdaLR(
            opt, lambda s: min(1.0, (s + 1) / 100) * 0.5 * (1 + np.cos(np.pi * s / steps)))
        t0 = time.time()
        model.train()
        for step in range(steps):
            train_step(model, opt, sched, collate([ds[4 * step + k] for k in range(4)]))
        print(f"| yaw_fraction {frac}, {steps} steps ({time.time() - t0:.0f} s) | {score(model, mcfg, data)} |",
              flush=True)


if __name__ == "__main__":
    main()
