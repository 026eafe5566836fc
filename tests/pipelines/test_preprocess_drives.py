"""``hapose preprocess`` of drives that are not in the KITTI layout: a folder of scans and ROS bags
give the store the KITTI layout of the same scans gives (KITTI's vertical-angle fix aside, which
belongs to KITTI's own data), and record what they assumed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from drives import simulated_root
from typer.testing import CliRunner

from hapose.cli.app import app
from hapose.datasets.sim.export import write_bag, write_cloud_folder
from hapose.pipelines.preprocess import run_preprocess
from hapose.preprocess import load_preprocess_config
from hapose.store import PoseStore

FRAMES = 10


@pytest.fixture(scope="module")
def sim_root(tmp_path_factory) -> Path:
    return simulated_root(tmp_path_factory, FRAMES, seed=6)


@pytest.fixture(scope="module")
def kitti_store(sim_root, dask_client, tmp_path_factory) -> Path:
    """The KITTI layout through the sim preset: the fast preset without the vertical-angle fix."""
    loc = tmp_path_factory.mktemp("store") / "kitti.zarr"
    run_preprocess(sim_root, loc, config=load_preprocess_config("sim"), client=dask_client, progress=False)
    return loc


def _points(loc: Path, name: str = "00") -> list[np.ndarray]:
    seq = PoseStore(loc).sequence(name)
    return [seq.scan(i) for i in range(seq.num_scans)]


def test_folder_with_the_fast_preset_equals_the_kitti_layout_without_the_fix(sim_root, kitti_store, dask_client,
                                                                              tmp_path):
    folder = write_cloud_folder(sim_root, tmp_path / "drive", ".bin")
    loc = tmp_path / "folder.zarr"
    run_preprocess(folder, loc, config=load_preprocess_config("fast"), client=dask_client, progress=False,
                   drive_options={"name": "04"})
    for got, want in zip(_points(loc, "04"), _points(kitti_store), strict=True):
        np.testing.assert_array_equal(got, want)
    ps = PoseStore(loc)
    entry = ps.attrs["sequences"]["04"]
    assert (entry["source"], entry["kitti_vertical_angle"]) == ("point-cloud-folder", False)
    assert entry["assumed"] == {"T_cam0_velo": "identity: no calib.txt, the scans are taken as in the sensor frame"}
    assert PoseStore(kitti_store).attrs["sequences"]["00"]["kitti_vertical_angle"] is False
    np.testing.assert_allclose(ps.sequence("04").poses_velo, PoseStore(kitti_store).sequence("00").poses_velo,
                               atol=1e-9)
    assert ps.verify() == {"04": FRAMES}


@pytest.mark.parametrize("kind", ["ros1", "ros2-mcap"])
def test_bag_gives_the_kitti_layouts_geometry(sim_root, kitti_store, dask_client, tmp_path, kind, monkeypatch):
    from hapose.datasets.formats.rosbag import BagScans

    bag = write_bag(sim_root, tmp_path / ("drive.bag" if kind == "ros1" else "drive"), kind)
    reads = []
    original = BagScans.load
    monkeypatch.setattr(BagScans, "load", lambda self, i: reads.append(i) or original(self, i))
    loc = tmp_path / "bag.zarr"
    run_preprocess(bag, loc, config=load_preprocess_config("sim"), client=dask_client, progress=False)
    assert reads == list(range(FRAMES))  # once each, in order: the bag is read sequentially
    for got, want in zip(_points(loc), _points(kitti_store), strict=True):
        # the same geometry; the bag's intensity is not read (kiss-icp's loader gives x y z), so reflectance is 0
        np.testing.assert_array_equal(got[:, :6], want[:, :6])
        assert not got[:, 6].any()
    np.testing.assert_allclose(np.diff(PoseStore(loc).sequence("00").array("timestamps")), 0.1, atol=1e-6)


def test_cli_preprocess_and_inspect_a_bag(sim_root, tmp_path):
    bag = write_bag(sim_root, tmp_path / "two.bag", "ros1", topics=("/front", "/top"))
    runner = CliRunner()
    out = tmp_path / "s.zarr"
    r = runner.invoke(app, ["preprocess", str(bag), str(out), "-q", "--workers", "1"])
    assert r.exit_code == 2
    assert r.output == (f"error: {bag} has 2 sensor_msgs/msg/PointCloud2 topics (/front, /top); name one with "
                        "--topic\n")
    assert not out.exists()
    r = runner.invoke(app, ["preprocess", str(bag), str(out), "-q", "--workers", "1", "--topic", "/top", "--name",
                            "12", "--config", "sim"])
    assert r.exit_code == 0, r.output
    assert f"sequence 12: {FRAMES} scans, written" in r.output
    r = runner.invoke(app, ["inspect", str(out)])
    assert r.exit_code == 0, r.output
    assert "source    12: rosbag\n" in r.output
    assert ("assumed   12 T_cam0_velo: identity: a bag carries no calibration here, the scans are taken as in the "
            "sensor frame\n") in r.output


def test_cli_preprocess_option_errors(sim_root, tmp_path):
    runner = CliRunner()
    out = tmp_path / "s.zarr"
    r = runner.invoke(app, ["preprocess", str(sim_root), str(out), "--topic", "/points"])
    assert (r.exit_code, r.output) == (2, f"error: --topic does not apply to a kitti drive ({sim_root})\n")
    (tmp_path / "empty").mkdir()
    r = runner.invoke(app, ["preprocess", str(tmp_path / "empty"), str(out)])
    assert r.exit_code == 2
    assert r.output.startswith(f"error: {tmp_path / 'empty'} is not a drive hapose reads; it reads kitti (")
    assert not out.exists()


def test_map_of_a_bag_with_a_tum_trajectory(sim_root, tmp_path):
    """`hapose map` reads any drive format, and a trajectory in TUM: the GT map is sharper than the
    identity one."""
    from hapose.datasets import open_kitti
    from hapose.pipelines.map import run_map
    from hapose.trajectories.tum_format import write_tum_poses

    (k,) = open_kitti(sim_root, ["00"])
    bag = write_bag(sim_root, tmp_path / "drive.bag", "ros1")
    write_tum_poses(tmp_path / "gt" / "03.tum", k.timestamps, k.poses_velo)  # the sensor's poses: no calibration
    write_tum_poses(tmp_path / "id" / "03.tum", k.timestamps, np.tile(np.eye(4), (FRAMES, 1, 1)))
    gt = run_map(bag, tmp_path / "gt", "03", tmp_path / "gt.ply", sharpness=True, progress=False)
    ident = run_map(bag, tmp_path / "id", "03", tmp_path / "id.ply", sharpness=True, progress=False,
                    drive_options={"format": "rosbag"})
    assert gt.scans == FRAMES and gt.points > 0
    assert ident.sharpness > 2.0 * gt.sharpness


def test_kiss_icp_baseline_on_a_folder_drive_writes_the_sensors_trajectory(sim_root, tmp_path):
    from hapose.datasets import open_kitti
    from hapose.trajectories import kitti_camera_to_velo
    from hapose.trajectories.files import read_sequence_trajectory

    (k,) = open_kitti(sim_root, ["00"])
    folder = write_cloud_folder(sim_root, tmp_path / "drive", ".pcd")
    r = CliRunner().invoke(app, ["baseline", "kiss-icp", str(folder), str(tmp_path / "kiss"), "--name", "05",
                                 "--format", "tum", "-q"])
    assert r.exit_code == 0, r.output
    poses, times = read_sequence_trajectory(tmp_path / "kiss", "05")
    np.testing.assert_allclose(times, k.timestamps, atol=1e-6)
    # the same scans in the KITTI layout, without the angle fix: the same trajectory, there in camera 0's
    # frame through calib.txt, here the sensor's own (no calibration)
    r = CliRunner().invoke(app, ["baseline", "kiss-icp", str(sim_root), str(tmp_path / "kitti"),
                                 "--no-kitti-correction", "-q"])
    assert r.exit_code == 0, r.output
    T_cam, _ = read_sequence_trajectory(tmp_path / "kitti", "00")
    np.testing.assert_allclose(poses, kitti_camera_to_velo(T_cam, k.T_cam0_velo), atol=1e-5)
    import json

    run = json.loads((tmp_path / "kiss" / "run.json").read_text())
    assert run["parameters"]["kitti_correction"] is False and run["drive_format"] == "point-cloud-folder"


def test_a_simulated_drive_gets_no_kitti_fix_whatever_the_preset(sim_root, kitti_store, dask_client, tmp_path):
    """``hapose simulate``'s scans have no elevation error to fix: the fast preset stores them as the
    sim preset does (the fix would bend their ground into a cone, which biases ICP's pitch). The
    same files without simulate/'s record are taken for KITTI's own data, and fixed."""
    import shutil

    from hapose.datasets.kitti import open_kitti

    assert (sim_root / "simulate" / "00.json").is_file() and open_kitti(sim_root)[0].kitti_correction is False
    loc = tmp_path / "fast.zarr"
    run_preprocess(sim_root, loc, config=load_preprocess_config("fast"), client=dask_client, progress=False)
    assert PoseStore(loc).attrs["sequences"]["00"]["kitti_vertical_angle"] is False
    for got, want in zip(_points(loc), _points(kitti_store), strict=True):
        np.testing.assert_array_equal(got, want)
    plain = tmp_path / "plain"
    shutil.copytree(sim_root, plain, ignore=shutil.ignore_patterns("simulate"))
    assert open_kitti(plain)[0].kitti_correction is True
    fixed = tmp_path / "fixed.zarr"
    run_preprocess(plain, fixed, config=load_preprocess_config("fast"), client=dask_client, progress=False)
    assert PoseStore(fixed).attrs["sequences"]["00"]["kitti_vertical_angle"] is True
    got, want = _points(fixed)[0], _points(kitti_store)[0]
    # the fix raises a point 80 m out by 0.29 m: far points move, and with them the voxels and the ground
    assert got.shape != want.shape or not np.array_equal(got, want)
