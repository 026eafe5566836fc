"""Where the network's rotation error on straight windows lies, and whether it is a gap between
drives trained on and drives never seen, or a floor the network does not get below anywhere.

For each checkpoint and each ``LABEL=STORE:SEQ,SEQ`` data set: the network alone (one pass) over
the evaluation's evenly spaced windows of 10 scans at stride 1 (up to 100 a drive), and over the
straight ones (GT turning less than the validation's threshold): the median window rotation
error (RMSE over the window's scans, rad) of the network and of the identity guess, how many
windows the network is worse than the identity on, and the last scan's rotation error split into
roll, pitch and yaw about the sensor's x, y and z axes (median |.|, and the mean of the yaw: a bias
if it is far from 0), beside the GT's own last-scan roll, pitch and yaw. Last, over all windows,
the correlation of the predicted last-scan roll, pitch and yaw with the GT's: whether the network
reads each at all.

Run from the repository root:
``python experiments/2026-12-21-spurious-yaw/straight_yaw.py NAME=CHECKPOINT ... LABEL=STORE:SEQS ...``
"""

import sys

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from hapose.eval.protocol import evenly_spaced_windows, is_turning
from hapose.model import ScanSampler, read_checkpoint
from hapose.pipelines.predict import predict_windows, read_sequence
from hapose.store import PoseStore
from hapose.trajectories import stitch_chain


def rotvec(R: np.ndarray) -> np.ndarray:
    return Rotation.from_matrix(R).as_rotvec()


def window_rows(model, sampler, W: int, store: str, names: list[str]) -> list[dict]:
    rows = []
    ps = PoseStore(store)
    for name in names:
        seq = ps.sequence(name)
        idx = np.arange(seq.num_scans)
        gt = np.linalg.solve(seq.poses_velo[0], seq.poses_velo)
        samples = read_sequence(seq, idx, sampler, num_workers=0).samples
        starts, outs = predict_windows(model, samples, W, W - 1, passes=1)
        est = stitch_chain(len(idx), starts, outs)
        for s in evenly_spaced_windows(len(gt), W, 100):
            g = np.linalg.solve(gt[s], gt[s : s + W])
            e = np.linalg.solve(est[s], est[s : s + W])
            err = rotvec(np.linalg.inv(g[:, :3, :3]) @ e[:, :3, :3])
            rows.append({
                "straight": not is_turning(g),
                "identity_r": float(np.sqrt(np.mean(np.linalg.norm(rotvec(g[:, :3, :3]), axis=1) ** 2))),
                "network_r": float(np.sqrt(np.mean(np.linalg.norm(err, axis=1) ** 2))),
                "network_t": float(np.sqrt(np.mean(np.linalg.norm(e[:, :3, 3] - g[:, :3, 3], axis=1) ** 2))),
                "err_last": err[-1],
                "gt_last": rotvec(g[-1, :3, :3]),
                "est_last": rotvec(e[-1, :3, :3]),
            })
    return rows


def main() -> None:
    torch.set_num_threads(2)
    pairs = [arg.split("=", 1) for arg in sys.argv[1:]]
    models = {k: v for k, v in pairs if ":" not in v}
    data = {k: (v.split(":")[0], v.split(":")[1].split(",")) for k, v in pairs if ":" in v}
    print("| model | data | windows | straight | network r, straight (median) | identity r, straight (median) "
          "| straight, network worse | last scan error roll / pitch / yaw (median abs) | yaw error mean "
          "| GT last scan roll / pitch / yaw (median abs) | corr(predicted, GT) roll / pitch / yaw, all windows |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, path in models.items():
        ckpt = read_checkpoint(path)
        mcfg = ckpt.model_config
        model, sampler = ckpt.load_model(), ScanSampler(mcfg)
        for label, (store, names) in data.items():
            rows = window_rows(model, sampler, mcfg.window, store, names)
            st = [r for r in rows if r["straight"]]
            est_all = np.array([r["est_last"] for r in rows])
            gt_all = np.array([r["gt_last"] for r in rows])
            corr = " / ".join(f"{np.corrcoef(est_all[:, a], gt_all[:, a])[0, 1]:.2f}" if len(rows) > 2 else "-"
                              for a in range(3))
            if not st:
                print(f"| {name} | {label} | {len(rows)} | 0 | | | | | | | {corr} |", flush=True)
                continue
            net = np.array([r["network_r"] for r in st])
            ident = np.array([r["identity_r"] for r in st])
            err = np.abs(np.array([r["err_last"] for r in st]))
            gt = np.abs(np.array([r["gt_last"] for r in st]))
            yaw_mean = np.array([r["err_last"][2] for r in st]).mean()
            print(f"| {name} | {label} | {len(rows)} | {len(st)} | {np.median(net):.4f} | {np.median(ident):.4f} "
                  f"| {int((net > ident).sum())} | {' / '.join(f'{v:.4f}' for v in np.median(err, axis=0))} "
                  f"| {yaw_mean:+.4f} | {' / '.join(f'{v:.4f}' for v in np.median(gt, axis=0))} | {corr} |", flush=True)


if __name__ == "__main__":
    main()
