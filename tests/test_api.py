"""``from hapose import PoseEstimator``: three lines give the poses ``hapose predict`` writes for a
drive of the same scans."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from hapose import PoseEstimator
from hapose.cli.app import app
from hapose.datasets import open_drive
from hapose.datasets.sim.export import write_cloud_folder
from hapose.errors import InvalidDatasetError
from hapose.trajectories import read_kitti_poses

FRAMES = 24


@pytest.fixture(scope="module")
def drive(tmp_path_factory) -> Path:
    """A simulated drive as a folder of .bin scans (not the KITTI layout: no vertical-angle fix)."""
    from hapose.datasets.sim import simulate_sequence

    root = tmp_path_factory.mktemp("api")
    simulate_sequence(root / "kitti", "00", num_frames=FRAMES, seed=21)
    return write_cloud_folder(root / "kitti", root / "drive", ".bin")


@pytest.fixture(scope="module")
def estimator() -> PoseEstimator:
    return PoseEstimator.from_pretrained(device="cpu")


def _predict_cli(drive: Path, out: Path, *extra: str) -> np.ndarray:
    runner = CliRunner()
    r = runner.invoke(app, ["preprocess", str(drive), str(out / "store.zarr"), "-q", "--workers", "1"])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["predict", str(out / "store.zarr"), str(out / "pred"), "-q", "--device", "cpu", *extra])
    assert r.exit_code == 0, r.output
    return read_kitti_poses(out / "pred" / "00.txt")


@pytest.mark.slow
def test_estimate_equals_hapose_predict(drive, estimator, tmp_path):
    (seq,) = open_drive(drive)
    scans = [seq.load_scan(i) for i in range(len(seq))]
    poses = estimator.estimate(scans)
    assert poses.shape == (FRAMES, 4, 4)
    np.testing.assert_array_equal(poses[0], np.eye(4))
    np.testing.assert_allclose(poses, _predict_cli(drive, tmp_path), atol=1e-6)
    # the trajectory is a real one: the sim car drives on, and GT is close (the network alone)
    driven = np.linalg.norm(seq.poses_velo[-1, :3, 3])
    assert driven > 3.0
    assert np.linalg.norm(poses[:, :3, 3] - seq.poses_velo[:, :3, 3], axis=1).max() < 0.25 * driven
    # x y z alone give the same poses (the model reads no reflectance)
    np.testing.assert_allclose(estimator.estimate([s[:, :3] for s in scans]), poses, atol=1e-9)


def test_estimate_with_passes_equals_hapose_predict_passes(drive, estimator, tmp_path):
    (seq,) = open_drive(drive)
    scans = [seq.load_scan(i) for i in range(len(seq))]
    poses = PoseEstimator.from_pretrained(device="cpu", passes=4).estimate(scans)
    np.testing.assert_allclose(poses, _predict_cli(drive, tmp_path, "--passes", "4"), atol=1e-6)
    # another estimate (a mirrored pass and a second point sample) of the same motion
    assert np.abs(poses - estimator.estimate(scans)).max() > 1e-4
    driven = np.linalg.norm(seq.poses_velo[-1, :3, 3])
    assert np.linalg.norm(poses[:, :3, 3] - seq.poses_velo[:, :3, 3], axis=1).max() < 0.25 * driven


@pytest.mark.slow
def test_refined_estimate_equals_hapose_predict_refine_icp(drive, tmp_path):
    (seq,) = open_drive(drive)
    scans = [seq.load_scan(i) for i in range(12)]
    sub = tmp_path / "drive"
    sub.mkdir()
    for i in range(12):
        (sub / seq.scans.files[i].name).write_bytes(seq.scans.files[i].read_bytes())
    poses = PoseEstimator.from_pretrained(device="cpu", refine=True).estimate(scans)
    np.testing.assert_allclose(poses, _predict_cli(sub, tmp_path, "--refine", "icp"), atol=1e-6)
    # refinement brings it close to GT
    assert np.abs(poses[:, :3, 3] - seq.poses_velo[:12, :3, 3]).max() < 0.2
    # loops are closed by default, as the command line's; loops=False is --loops off
    est = PoseEstimator.from_pretrained(device="cpu", refine=True)
    assert est.predict_config.refine.loops.enabled
    off = PoseEstimator.from_pretrained(device="cpu", refine=True, loops=False)
    assert not off.predict_config.refine.loops.enabled
    np.testing.assert_allclose(off.estimate(scans), _predict_cli(sub, tmp_path / "off", "--refine", "icp",
                                                                 "--loops", "off"), atol=1e-6)


def test_estimate_refuses_what_is_not_a_list_of_scans(estimator):
    with pytest.raises(InvalidDatasetError) as e:
        estimator.estimate([np.zeros((10, 3))])
    assert str(e.value) == "estimate() got 1 scan(s); a trajectory needs at least 2"
    with pytest.raises(InvalidDatasetError) as e:
        estimator.estimate([np.zeros((10, 3)), np.zeros((10, 2))])
    assert str(e.value) == "scan 1 has shape (10, 2) (float64); expected (N, 3) x y z or (N, 4) x y z reflectance " \
                           "numbers"
    with pytest.raises(InvalidDatasetError) as e:  # complex numbers are not cast to their real part
        estimator.estimate([np.zeros((10, 3)), np.zeros((10, 3), dtype=complex)])
    assert str(e.value) == "scan 1 has shape (10, 3) (complex128); expected (N, 3) x y z or (N, 4) x y z " \
                           "reflectance numbers"
    with pytest.raises(InvalidDatasetError) as e:
        estimator.estimate([np.zeros((10, 3))] * 3, timestamps=[0.0, 0.1])
    assert str(e.value) == "timestamps has shape (2,); expected (3,), one per scan"
    with pytest.raises(InvalidDatasetError) as e:
        estimator.estimate([np.zeros((10, 3))] * 3)
    assert str(e.value) == "only 0 of the 3 scans keep enough points after preprocessing; a trajectory needs at least 2"


def test_the_estimator_runs_the_bundled_models_preset(estimator):
    from hapose.preprocess import load_preprocess_config

    assert estimator.source == "bundled:hapose-cpu-v1.pt"
    # the default preset as the model was trained on it, before the preset kept the ground for ICP
    fast = load_preprocess_config("fast")
    assert estimator.preprocess_config.ground.keep_points == 0 and fast.ground.keep_points == 4096
    assert estimator.preprocess_config == fast.model_copy(
        update={"ground": fast.ground.model_copy(update={"keep_points": 0})})
    assert (estimator.predict_config.window, estimator.predict_config.stride) == (10, 9)


def test_import_hapose_stays_light():
    code = "import sys, hapose; assert 'torch' not in sys.modules and 'open3d' not in sys.modules; " \
           "print(hapose.PoseEstimator.__name__)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout == "PoseEstimator\n"
