"""Can the bundled network's architecture fit a handful of windows to below the identity's
rotation on the straight ones, when those windows are all it trains on?

Warm-started from a checkpoint, the network trains on every window of 10 scans at stride 1 of the
given drives, each read once with one fixed point sample (no augmentation: the very windows it
is scored on), 4 a step drawn at random, Adam with a cosine schedule from 3e-4 to 0, gradients
clipped to norm 1, the pair loss with rotation weighted 100 (the bundled recipe's). Every 250
steps it scores those windows with the raw weights (no moving average): window APE over all of
them, and over the straight ones the median window rotation error of the network and of the
identity, the median |yaw| error of the last scan, and the windows the network is worse than the
identity on.

Run from the repository root:
``python experiments/2026-12-21-spurious-yaw/memorise.py CHECKPOINT STORE SEQ[,SEQ...] STEPS``
"""

import sys
import time

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from hapose.eval.protocol import is_turning
from hapose.model import read_checkpoint
from hapose.model.loss import LossConfig, pose_loss
from hapose.pipelines.train import WindowDataset, WindowSpec
from hapose.pipelines.train.data import collate
from hapose.store import PoseStore

LOSS = LossConfig(beta=100.0)


def rms_angle(R: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.linalg.norm(Rotation.from_matrix(R).as_rotvec(), axis=1) ** 2)))


def score(model, items: list[dict]) -> dict:
    model.eval()
    rows = []
    with torch.no_grad():
        for i in range(0, len(items), 8):
            batch = collate(items[i : i + 8])
            pred = model(**batch["scans"].inputs("cpu")).numpy().astype(np.float64)
            for g, e in zip(batch["poses"].numpy().astype(np.float64), pred):
                E = np.linalg.inv(g[:, :3, :3]) @ e[:, :3, :3]
                rows.append((is_turning(g), rms_angle(g[:, :3, :3]), rms_angle(E),
                             abs(Rotation.from_matrix(E[-1]).as_rotvec()[2]),
                             np.sqrt(np.mean(np.linalg.norm(e[:, :3, 3] - g[:, :3, 3], axis=1) ** 2))))
    a = np.array(rows, dtype=float)
    st = a[:, 0] == 0
    return {"windows": len(a), "straight": int(st.sum()), "ape_t": round(a[:, 4].mean(), 4),
            "ape_r": round(a[:, 2].mean(), 5), "straight_r_median": round(float(np.median(a[st, 2])), 5),
            "identity_r_median": round(float(np.median(a[st, 1])), 5),
            "straight_yaw_err_median": round(float(np.median(a[st, 3])), 5),
            "straight_worse": int((a[st, 2] > a[st, 1]).sum())}


def train_step(model, opt, sched, batch: dict):
    """One step of the bundled recipe's loss (rotation weighted 100), gradients clipped to norm 1;
    returns the loss."""
    loss, _ = pose_loss(model(**batch["scans"].inputs("cpu")), batch["poses"], LOSS)
    opt.zero_grad()
    loss.backward()
    torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
    opt.step()
    sched.step()
    return loss


def main() -> None:
    torch.set_num_threads(2)
    torch.manual_seed(0)
    ckpt_path, store, seqs, steps = sys.argv[1], sys.argv[2], sys.argv[3].split(","), int(sys.argv[4])
    ckpt = read_checkpoint(ckpt_path)
    mcfg = ckpt.model_config
    model = ckpt.load_model()
    ps = PoseStore(store)
    specs = [WindowSpec(q, s, 1, mcfg.window) for q in seqs for s in range(ps.sequence(q).num_scans - mcfg.window + 1)]
    ds = WindowDataset(store, seqs, mcfg, specs=specs, seed=0)
    items = [ds[i] for i in range(len(ds))]  # one fixed point sample a window
    print("step 0", score(model, items), flush=True)
    opt = torch.optim.Adam(model.parameters(), lr=3e-4)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    rng = np.random.default_rng(0)
    t0 = time.time()
    for step in range(1, steps + 1):
        model.train()
        loss = train_step(model, opt, sched, collate([items[i] for i in rng.integers(len(items), size=4)]))
        if step % 250 == 0:
            print(f"step {step} ({time.time() - t0:.0f} s) loss {float(loss.detach()):.4f} "
                  f"lr {sched.get_last_lr()[0]:.1e}", score(model, items), flush=True)


if __name__ == "__main__":
    main()
