"""Where a trained model's validation error lies: ``python benchmarks/val_breakdown.py CKPT STORE [SEQS]``.

For each sequence (default: the run's validation sequences) it scores the evenly spread windows of
the run's validation protocol and prints the window APE of the model and of the blind guesses,
then, over the held-out and over the trained-on sequences, how well the predicted yaw follows the
true one: the correlation of the final scan's yaw on the turning windows, and the spurious yaw on
the straight ones (median and 90th percentile of |yaw| of the final scan). Pass training
sequences too (e.g. ``08,09,00,10``) to compare held-out drives with drives the model was fitted on.
"""

from __future__ import annotations

import sys

import numpy as np

from hapose.model.config import ModelConfig
from hapose.pipelines.predict import load_model
from hapose.pipelines.train import _val_specs, blind_guesses, evaluate_windows, is_turning, load_checkpoint, mean_motion
from hapose.pipelines.windows import WindowDataset
from hapose.store import PoseStore


def yaw(T: np.ndarray) -> np.ndarray:
    return np.arctan2(T[..., 1, 0], T[..., 0, 0])


def main(ckpt_path: str, location: str, seqs: str | None = None) -> None:
    ckpt = load_checkpoint(ckpt_path)
    model = load_model(ckpt)
    mcfg, tcfg = ModelConfig.model_validate(ckpt["config"]["model"]), ckpt["config"]["train"]
    store = PoseStore(location)
    val = list(tcfg["val_sequences"])
    train = tcfg["train_sequences"] or [s for s in store.complete_sequences if s not in val]
    guesses = blind_guesses(mean_motion([store.sequence(s).poses for s in train]), mcfg.window)
    names = seqs.split(",") if seqs else val
    true_yaw, pred_yaw, turning, held = [], [], [], []
    print(f"{ckpt_path} (step {ckpt['step']}) on {location}")
    for name in names:
        specs = _val_specs(store, [name], mcfg.window, tcfg["val_windows"])
        ds = WindowDataset(location, [name], window=mcfg.window, num_points=mcfg.num_points, sample_range=mcfg.sample_range,
                           channels=mcfg.in_channels, specs=specs, seed=tcfg["seed"])
        in_val = name in val

        def record(p: np.ndarray, g: np.ndarray) -> None:
            true_yaw.append(yaw(g[-1]))
            pred_yaw.append(yaw(p[-1]))
            turning.append(is_turning(g))
            held.append(in_val)

        res = evaluate_windows(model, ds, "cpu", guesses=guesses, on_window=record)
        role = "held out" if in_val else "trained on"
        print(f"  {name} ({role}, {res['windows']} windows, {res['turning']['windows']} turning): model "
              f"{res['ape_t']:.3f} m / {res['ape_r']:.4f} rad | mean motion {res['mean_motion_ape_t']:.3f} m / "
              f"{res['mean_motion_ape_r']:.4f} rad | identity {res['identity_ape_t']:.3f} m / {res['identity_ape_r']:.4f} rad")
    t, p, turn, held = np.array(true_yaw), np.array(pred_yaw), np.array(turning, dtype=bool), np.array(held, dtype=bool)
    for group, sel in (("held-out", held), ("trained-on", ~held)):
        turn_g, straight_g = sel & turn, sel & ~turn
        if turn_g.sum() > 1:
            print(f"  {group} turning windows ({turn_g.sum()}): yaw of the last scan, correlation predicted/true "
                  f"{np.corrcoef(t[turn_g], p[turn_g])[0, 1]:.3f}, predicted/true ratio (least squares) "
                  f"{float(t[turn_g] @ p[turn_g] / (t[turn_g] @ t[turn_g])):.2f}")
        if straight_g.any():
            a = np.abs(p[straight_g])
            print(f"  {group} straight windows ({straight_g.sum()}): |predicted yaw| of the last scan median "
                  f"{np.median(a):.4f} rad, 90th percentile {np.percentile(a, 90):.4f} rad (true: median "
                  f"{np.median(np.abs(t[straight_g])):.4f})")


if __name__ == "__main__":
    if len(sys.argv) not in (3, 4):
        sys.exit(__doc__.splitlines()[0])
    main(*sys.argv[1:])
