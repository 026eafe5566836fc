"""Where a trained model's validation error lies: ``python benchmarks/val_breakdown.py CKPT STORE [SEQS]``.

For each sequence (default: the run's validation sequences) it scores the evenly spread windows of
the run's validation protocol and prints the window APE of the model and of the blind guesses,
then, over the held-out and over the trained-on sequences, how well the predicted yaw follows the
true one: the correlation of the final scan's yaw on the turning windows, and the spurious yaw on
the straight ones (median and 90th percentile of |yaw| of the final scan). Pass training
sequences too (e.g. ``08,09,00,10``) to compare held-out drives with drives the model was fitted on.

Then whether the model reads its motion from the scans at all: the correlation of the predicted
distance to the final scan with the true one, and what it predicts for a stopped car, each window
replaced by its first scan W times (each copy sampled anew; truth 0 m). A model that judges the
speed from what a scene looks like, not from how the scans differ, predicts the same distance for
those as for the real windows. Last, whether it reads a translation it cannot mistake: windows of
the first scan's sampled points moved back v m a scan along x (the same points every scan, so a
sensor going forward (W - 1) v m, v = 0, 0.5, 1, 2), and the forward distance it predicts.
"""

from __future__ import annotations

import sys

import numpy as np
import torch

from hapose.eval.protocol import is_turning
from hapose.model import read_checkpoint
from hapose.pipelines.train import WindowDataset, WindowSpec, validate_windows
from hapose.pipelines.train.validation import blind_guesses, mean_motion, validation_windows
from hapose.store import PoseStore


def yaw(T: np.ndarray) -> np.ndarray:
    return np.arctan2(T[..., 1, 0], T[..., 0, 0])


SHIFTS = (0.0, 0.5, 1.0, 2.0)  # m a scan


def main(ckpt_path: str, location: str, seqs: str | None = None) -> None:
    ckpt = read_checkpoint(ckpt_path)
    model = ckpt.load_model()
    mcfg, tcfg = ckpt.model_config, ckpt.config["train"]
    store = PoseStore(location)
    val = list(tcfg["val_sequences"])
    train = tcfg["train_sequences"] or [s for s in store.complete_sequences if s not in val]
    guesses = blind_guesses(mean_motion([store.sequence(s).poses_velo for s in train]), mcfg.window)
    names = seqs.split(",") if seqs else val
    true_yaw, pred_yaw, turning, held = [], [], [], []
    true_dist, pred_dist, stopped_dist, shifted = [], [], [], []
    print(f"{ckpt_path} (step {ckpt.step}) on {location}")
    for name in names:
        specs = validation_windows(store, [name], mcfg.window, tcfg["val_windows"])
        ds = WindowDataset(location, [name], mcfg, specs=specs, seed=tcfg["seed"])
        in_val = name in val

        def record(p: np.ndarray, g: np.ndarray, in_val: bool = in_val) -> None:
            true_yaw.append(yaw(g[-1]))
            pred_yaw.append(yaw(p[-1]))
            turning.append(is_turning(g))
            held.append(in_val)
            true_dist.append(np.linalg.norm(g[-1, :3, 3]))
            pred_dist.append(np.linalg.norm(p[-1, :3, 3]))

        res = validate_windows(model, ds, "cpu", guesses=guesses, on_window=record).to_dict()
        stopped = WindowDataset(location, [name], mcfg, seed=tcfg["seed"],
                                specs=[WindowSpec(s.sequence, s.start, 0, s.window) for s in specs])
        validate_windows(
            model, stopped, "cpu", on_window=lambda p, g: stopped_dist.append(np.linalg.norm(p[-1, :3, 3]))
        )
        if in_val:
            for k in range(0, len(stopped), max(1, len(stopped) // 5)):
                scans = stopped[k]["scans"]
                first = (scans.reference if scans.reference is not None else scans.points)[0]  # all rows read
                steps = np.arange(mcfg.window, dtype=np.float32)[:, None, None]
                rows = np.stack([first - v * steps * np.eye(first.shape[1], dtype=np.float32)[0] for v in SHIFTS])
                with torch.no_grad():
                    shifted.append(model(**ds.sampler.split(rows).inputs())[:, -1, 0, 3].numpy())
        role = "held out" if in_val else "trained on"
        print(
            f"  {name} ({role}, {res['windows']} windows, {res['turning']['windows']} turning): model "
            f"{res['ape_t']:.3f} m / {res['ape_r']:.4f} rad | mean motion {res['mean_motion_ape_t']:.3f} m / "
            f"{res['mean_motion_ape_r']:.4f} rad | identity "
            f"{res['identity_ape_t']:.3f} m / {res['identity_ape_r']:.4f} rad"
        )
    t, p, turn, held = np.array(true_yaw), np.array(pred_yaw), np.array(turning, dtype=bool), np.array(held, dtype=bool)
    dt, dp, ds0 = np.array(true_dist), np.array(pred_dist), np.array(stopped_dist)
    for group, sel in (("held-out", held), ("trained-on", ~held)):
        if sel.sum() > 1:
            print(
                f"  {group} windows ({sel.sum()}): distance to the final scan true {dt[sel].mean():.2f} +- "
                f"{dt[sel].std():.2f} m, predicted {dp[sel].mean():.2f} +- {dp[sel].std():.2f} m, correlation "
                f"{np.corrcoef(dt[sel], dp[sel])[0, 1]:.3f}; on the first scan repeated (a stopped car, truth 0 m) "
                f"predicted {ds0[sel].mean():.2f} +- {ds0[sel].std():.2f} m"
            )
        if group == "held-out" and shifted:
            pred = np.mean(shifted, axis=0)
            print(
                f"  held-out first scans moved v m a scan (the same points; truth "
                f"{', '.join(f'{(mcfg.window - 1) * v:g}' for v in SHIFTS)} m "
                f"forward for v = {', '.join(f'{v:g}' for v in SHIFTS)}): predicted "
                f"{', '.join(f'{x:.2f}' for x in pred)} m ({len(shifted)} scans)"
            )
        turn_g, straight_g = sel & turn, sel & ~turn
        if turn_g.sum() > 1:
            print(
                f"  {group} turning windows ({turn_g.sum()}): yaw of the last scan, correlation predicted/true "
                f"{np.corrcoef(t[turn_g], p[turn_g])[0, 1]:.3f}, predicted/true ratio (least squares) "
                f"{float(t[turn_g] @ p[turn_g] / (t[turn_g] @ t[turn_g])):.2f}"
            )
        if straight_g.any():
            a = np.abs(p[straight_g])
            print(
                f"  {group} straight windows ({straight_g.sum()}): |predicted yaw| of the last scan median "
                f"{np.median(a):.4f} rad, 90th percentile {np.percentile(a, 90):.4f} rad (true: median "
                f"{np.median(np.abs(t[straight_g])):.4f})"
            )


if __name__ == "__main__":
    if len(sys.argv) not in (3, 4):
        sys.exit(__doc__.splitlines()[0])
    main(*sys.argv[1:])
