"""A scan left without usable points (all NaN here) is a missing scan: training skips it and
prediction interpolates its pose in time, as for a scan skipped as broken."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from hapose.pipelines.predict import run_predict
from hapose.pipelines.preprocess import run_preprocess
from hapose.preprocess import load_preprocess_config
from hapose.store import PoseStore
from hapose.trajectories import interpolate_missing, kitti_camera_to_velo, read_kitti_poses

pytestmark = pytest.mark.kitti


def _drive_with_a_nan_scan(kitti_sample, root, num_scans=6, bad=3):
    """Seq 00's first ``num_scans`` scans of the real sample, scan ``bad`` all NaN."""
    src, dst = kitti_sample / "sequences" / "00", root / "sequences" / "00"
    (dst / "velodyne").mkdir(parents=True)
    for i in range(num_scans):
        shutil.copy(src / "velodyne" / f"{i:06d}.bin", dst / "velodyne" / f"{i:06d}.bin")
    shutil.copy(src / "calib.txt", dst / "calib.txt")
    (dst / "times.txt").write_text("".join((src / "times.txt").read_text().splitlines(True)[:num_scans]))
    (root / "poses").mkdir()
    poses = (kitti_sample / "poses" / "00.txt").read_text().splitlines(True)[:num_scans]
    (root / "poses" / "00.txt").write_text("".join(poses))
    scan = dst / "velodyne" / f"{bad:06d}.bin"
    raw = np.fromfile(scan, dtype=np.float32).reshape(-1, 4)
    raw[:, :3] = np.nan
    raw.tofile(scan)
    return root


@pytest.fixture(scope="module")
def checkpoint(sample_store, tmp_path_factory):
    from drives import train_tiny_checkpoint

    return train_tiny_checkpoint(sample_store, tmp_path_factory.mktemp("run"), window=3)


def test_predict_interpolates_a_scan_without_points(kitti_sample, dask_client, checkpoint, tmp_path):
    root = _drive_with_a_nan_scan(kitti_sample, tmp_path / "kitti")
    store = tmp_path / "store"
    run_preprocess(root, store, config=load_preprocess_config("fast"), skip_bad_scans=True, client=dask_client,
                   progress=False)
    seq = PoseStore(store).sequence("00")
    assert seq.array("scan_ok").tolist() == [True, True, True, False, True, True]
    assert seq.entry["missing_frames"] == [3]

    out = tmp_path / "pred"
    run_predict(store, checkpoint, out, num_workers=0, progress=False)
    info = json.loads((out / "run.json").read_text())["sequences"]["00"]
    assert info["missing_frames"] == [3] and info["num_scans"] == 6
    assert info["windows"] == 2  # windows of 3 over the 5 valid scans, stride 2: starts 0 and 2
    T_velo = kitti_camera_to_velo(read_kitti_poses(out / "00.txt"), seq.T_cam0_velo)
    valid = seq.array("scan_ok").astype(bool)
    # scan 3's pose is the interpolation in time between scans 2 and 4, not one the network gave
    np.testing.assert_allclose(interpolate_missing(T_velo, valid, seq.array("timestamps")), T_velo, atol=1e-9)
