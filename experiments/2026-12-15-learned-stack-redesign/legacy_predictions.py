"""``python legacy_predictions.py STORE``: the largest difference between the predictions the
legacy checkpoints made at commit aa1fc9e (tests/data/legacy_checkpoints/expected_poses.npz) and
today's, on the KITTI sample store (fast preset), sequence 07, windows of 5, stride 2."""

import sys
import tempfile
from pathlib import Path

import numpy as np

from hapose.pipelines.predict import PredictConfig, run_predict
from hapose.trajectories import read_kitti_poses

store = sys.argv[1]
legacy = Path(__file__).resolve().parents[2] / "tests" / "data" / "legacy_checkpoints"
expected = np.load(legacy / "expected_poses.npz")
for name in ("cpu_like", "variants"):
    for stitch in ("chain", "graph"):
        out = Path(tempfile.mkdtemp())
        run_predict(store, legacy / f"{name}.pt", out, sequences=["07"], num_workers=0, progress=False,
                    config=PredictConfig(window=5, stride=2, stitch=stitch, device="cpu"))
        got, old = read_kitti_poses(out / "07.txt"), expected[f"{name}_{stitch}"]
        print(f"{name:9s} {stitch:5s} max |new - old| = {np.abs(got - old).max():.2e}; "
              f"last scan at {np.linalg.norm(old[-1, :3, 3]):.3f} m")
