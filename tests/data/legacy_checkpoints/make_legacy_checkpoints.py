"""How the legacy checkpoints beside this file were made (kept as their record; it does not run
on later code).

Run once at commit aa1fc9e, the last one with the flat ``model:`` config, from the repository
root: ``python tests/data/legacy_checkpoints/make_legacy_checkpoints.py``. It preprocesses the
real KITTI sample with the ``fast`` preset (as ``tests/conftest.py``'s ``sample_store`` does),
trains two tiny networks for 3 steps on 00, 03 and 05 with that commit's trainer (every model
option of the time in one or the other), predicts sequence 07 with that commit's predictor and
(windows of 5, stride 2) and keeps the trajectories (read back from the ``07.txt`` files) in ``expected_poses.npz``.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import numpy as np

from hapose.pipelines.predict import run_predict
from hapose.pipelines.preprocess import run_preprocess
from hapose.pipelines.train import load_run_config, run_train
from hapose.preprocess import load_preprocess_config
from hapose.trajectories import read_kitti_poses

HERE = Path(__file__).resolve().parent
SAMPLE = HERE.parents[2].parent / "shared" / "kitti"

TINY = {"num_points": 64, "window": 10, "dgcnn_k": 8, "normal_lift": [8, 16], "dgcnn_channels": [16, 16],
        "embed_dim": 32, "point_heads": 2, "point_layers": 1, "point_ff": 32, "scan_heads": 2, "scan_layers": 1,
        "scan_ff": 32, "decoder_hidden": [32, 16], "translation_scale": 10.0}
VARIANTS = {
    # the cpu preset's extensions, voxel sampling, the weights' moving average
    "cpu_like": {"model": {**TINY, "cross_scan": "previous", "cross_k": 4, "cross_channels": 8, "cross_points": 256,
                           "mean_pool": True, "decoder_steps": "incremental", "sampling": "voxel",
                           "sampling_voxel": 2.0},
                 "train": {"ema_decay": 0.99}},
    # the other options of the time
    "variants": {"model": {**TINY, "cross_scan": "first", "cross_k": 2, "cross_channels": 8, "cross_scale": 3.0,
                           "decoder_difference": True, "difference_scale": 5.0, "first_graph": "xyz",
                           "encoder_norm": "point", "sampling": "farthest", "sampling_pool": 2,
                           "sample_range": 30.0, "use_reflectance": True, "top_s": 2, "scan_attention": "full",
                           "rotation": "9d", "dropout": 0.1},
                 "train": {}},
}


def main() -> None:
    tmp = Path(tempfile.mkdtemp())
    store = tmp / "store.zarr"
    run_preprocess(SAMPLE, store, config=load_preprocess_config("fast"), workers=2, progress=False)
    expected = {}
    for name, over in VARIANTS.items():
        train = {"steps": 3, "batch_size": 2, "warmup_steps": 1, "num_workers": 0, "val_sequences": ["07"],
                 "val_windows": 1, "val_every": 3, "checkpoint_every": 3, "log_every": 1, **over["train"]}
        cfg = load_run_config("cpu", overrides={"model": over["model"], "train": train})
        # the cpu preset's own extensions stay only where the variant names them
        model = {k: v for k, v in cfg.model.model_dump(mode="json").items()}
        for key, default in (("cross_scan", "none"), ("cross_points", 0), ("mean_pool", False),
                             ("decoder_steps", "absolute")):
            model[key] = over["model"].get(key, default)
        cfg = load_run_config("cpu", overrides={"model": model, "train": train})
        run = tmp / name
        run_train(store, run, cfg, progress=False)
        shutil.copy(run / "checkpoints" / "last.pt", HERE / f"{name}.pt")
        for stitch in ("chain", "graph"):
            out = tmp / f"pred_{name}_{stitch}"
            run_predict(store, run / "checkpoints" / "last.pt", out, sequences=["07"], window=5, stride=2, stitch=stitch,
                        device="cpu", num_workers=0, progress=False)
            expected[f"{name}_{stitch}"] = read_kitti_poses(out / "07.txt")
    np.savez_compressed(HERE / "expected_poses.npz", **expected)
    shutil.rmtree(tmp)


if __name__ == "__main__":
    main()
