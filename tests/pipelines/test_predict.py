"""Prediction: window layout, stitching, frames, missing scans, the files written, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hapose.datasets import open_kitti
from hapose.errors import ConfigError, HaposeError
from hapose.geometry import make_se3, rotation_about_axis
from hapose.pipelines.predict import PredictConfig, run_predict
from hapose.trajectories import (
    assemble_trajectory,
    interpolate_missing,
    read_kitti_poses,
    stitch_chain,
    stitch_graph,
    window_starts,
)


def drive(n, seed=0):
    """A curving trajectory ``(n, 4, 4)``, first pose identity."""
    rng = np.random.default_rng(seed)
    T = [np.eye(4)]
    for _ in range(n - 1):
        step = make_se3(rotation_about_axis(np.array([0, 0, 1.0]), rng.uniform(-0.05, 0.05)), [rng.uniform(0.5, 1.5), rng.normal(0, 0.05), 0])
        T.append(T[-1] @ step)
    return np.stack(T)


def windows_of(T, starts, w, noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for s in starts:
        P = np.linalg.inv(T[s]) @ T[s : s + w]
        if noise:
            for k in range(1, len(P)):
                P[k] = P[k] @ make_se3(rotation_about_axis(rng.normal(size=3), rng.normal(0, noise / 10)), rng.normal(0, noise, 3))
        out.append(P)
    return out


def test_window_starts_cover_every_scan():
    assert window_starts(25, 10, 9) == [0, 9, 15]
    assert window_starts(19, 10, 9) == [0, 9]
    assert window_starts(7, 10, 9) == [0]
    assert window_starts(12, 4, 2) == [0, 2, 4, 6, 8]
    for F, w, s in [(100, 10, 9), (57, 10, 5), (33, 5, 1)]:
        st = window_starts(F, w, s)
        assert st[0] == 0 and st[-1] + w == F
        assert all(b - a <= s for a, b in zip(st, st[1:]))


@pytest.mark.parametrize("stitch", [stitch_chain, stitch_graph])
def test_exact_windows_rebuild_the_trajectory(stitch):
    T = drive(40)
    starts = window_starts(40, 10, 4)
    np.testing.assert_allclose(stitch(40, starts, windows_of(T, starts, 10)), T, atol=1e-6)


def test_graph_fusion_of_overlapping_noisy_windows_drifts_less_than_chaining():
    T = drive(200, seed=1)
    starts = window_starts(200, 10, 3)
    noisy = windows_of(T, starts, 10, noise=0.05, seed=2)
    chain = stitch_chain(200, starts, noisy)
    graph = stitch_graph(200, starts, noisy)
    err_chain = np.linalg.norm(chain[:, :3, 3] - T[:, :3, 3], axis=1)
    err_graph = np.linalg.norm(graph[:, :3, 3] - T[:, :3, 3], axis=1)
    assert np.sqrt(np.mean(err_graph**2)) < np.sqrt(np.mean(err_chain**2))


def test_interpolation_of_missing_scans():
    T = drive(5)
    valid = np.array([True, True, False, True, True])
    times = np.arange(5) * 0.1
    holes = T.copy()
    holes[2] = np.nan
    filled = interpolate_missing(holes, valid, times)
    np.testing.assert_allclose(filled[2, :3, 3], (T[1, :3, 3] + T[3, :3, 3]) / 2, atol=1e-9)
    np.testing.assert_array_equal(filled[valid], T[valid])


@pytest.mark.kitti
def test_gt_windows_give_back_kittis_own_camera_poses(kitti_sample):
    """With exact window outputs, the written trajectory is KITTI's poses/XX.txt: frames and
    directions of the camera conversion are right."""
    seq = open_kitti(kitti_sample, "00")[0]
    F = len(seq)
    starts = window_starts(F, 4, 3)
    T_cam = assemble_trajectory(windows_of(seq.poses_velo, starts, 4), starts, np.ones(F, bool), seq.timestamps, seq.T_cam0_velo)
    gt = read_kitti_poses(kitti_sample / "poses" / "00.txt")
    np.testing.assert_allclose(T_cam, np.linalg.inv(gt[0]) @ gt, atol=1e-6)
    assert np.array_equal(T_cam[0], np.eye(4))


@pytest.fixture(scope="module")
def tiny_checkpoint(sample_store, tmp_path_factory):
    from hapose.pipelines.train import load_run_config, run_train

    model = {"window": 4, "sampling": {"num_points": 32},
             "encoder": {"k": 6, "normal_lift": [8, 8], "channels": [16], "embed_dim": 16},
             "attention": {"point_layers": 1, "point_ff": 32, "scan_layers": 1, "scan_ff": 32},
             "decoder": {"hidden": [16, 16]}}
    cfg = load_run_config("cpu", overrides={"model": model, "train": {"steps": 2, "batch_size": 2, "num_workers": 0}})
    run = tmp_path_factory.mktemp("run")
    run_train(sample_store, run, cfg, progress=False)
    return run / "checkpoints" / "last.pt"


@pytest.mark.kitti
def test_predict_writes_kitti_files_and_run_json(sample_store, tiny_checkpoint, tmp_path):
    out = tmp_path / "pred"
    report = run_predict(sample_store, tiny_checkpoint, out, sequences=["00", "07"], config=PredictConfig(batch_size=3),
                         num_workers=0, progress=False)
    assert sorted(p.name for p in out.iterdir()) == ["00.txt", "07.txt", "run.json"]
    T = read_kitti_poses(out / "00.txt")
    assert T.shape == (11, 4, 4) and np.array_equal(T[0], np.eye(4))
    run = json.loads((out / "run.json").read_text())
    assert run["checkpoint_sha256"].startswith("sha256:") and run["checkpoint_step"] == 2
    assert run["parameters"] == {"window": 4, "stride": 3, "batch_size": 3, "device": "cpu", "stitch": "chain", "seed": 0,
                                 "sampling": {"num_points": 32, "method": "random", "pool": 4, "voxel": 3.0,
                                              "max_range": None, "reference_points": 1024}}
    assert run["method"] == "hapose" and run["frame"].startswith("KITTI camera 0: ")
    assert run["sequences"]["00"]["windows"] == 4  # starts 0, 3, 6, 7
    assert run["store_fingerprint"] == run["trained_on_store"]
    assert report.scans == 21
    # Same inputs, same bytes.
    run_predict(sample_store, tiny_checkpoint, tmp_path / "again", sequences=["00", "07"], config=PredictConfig(batch_size=3),
                num_workers=0, progress=False)
    assert (tmp_path / "again" / "00.txt").read_bytes() == (out / "00.txt").read_bytes()
    # Other batches, the same poses: the sampled points depend on the window, not on its batch (the
    # bytes may differ in the last digits, as CPU kernels sum batches of other shapes in another order).
    run_predict(sample_store, tiny_checkpoint, tmp_path / "b2", sequences=["00"], config=PredictConfig(batch_size=2),
                num_workers=0, progress=False)
    np.testing.assert_allclose(read_kitti_poses(tmp_path / "b2" / "00.txt"), T, atol=1e-6)


@pytest.mark.kitti
def test_predict_bad_input(sample_store, tiny_checkpoint, tmp_path):
    with pytest.raises(ConfigError) as exc:
        run_predict(sample_store, tiny_checkpoint, tmp_path / "p", config=PredictConfig(window=5), progress=False)
    assert str(exc.value) == "--window 5: the checkpoint was trained on windows of 4; use 2 to 4"
    with pytest.raises(ConfigError) as exc:
        run_predict(sample_store, tiny_checkpoint, tmp_path / "p", config=PredictConfig(stride=4), progress=False)
    assert str(exc.value) == "--stride 4: consecutive windows must share a scan; use 1 to 3 for windows of 4"
    with pytest.raises(ConfigError) as exc:
        run_predict(sample_store, tiny_checkpoint, tmp_path / "p", config=PredictConfig(window=0), progress=False)
    assert str(exc.value) == "--window 0: the checkpoint was trained on windows of 4; use 2 to 4"
    with pytest.raises(ConfigError) as exc:
        run_predict(sample_store, tiny_checkpoint, tmp_path / "p", config=PredictConfig(stride=0), progress=False)
    assert str(exc.value) == "--stride 0: consecutive windows must share a scan; use 1 to 3 for windows of 4"
    with pytest.raises(ConfigError) as exc:
        run_predict(sample_store, tiny_checkpoint, tmp_path / "p", config=PredictConfig(stitch="tree"), progress=False)
    assert str(exc.value) == "--stitch 'tree': expected chain or graph"
    with pytest.raises(HaposeError) as exc:
        run_predict(sample_store, tmp_path / "none.pt", tmp_path / "p", progress=False)
    assert str(exc.value) == f"{tmp_path / 'none.pt'} does not exist; expected a checkpoint written by 'hapose train'"
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(HaposeError) as exc:
        run_predict(sample_store, tmp_path / "junk.pt", tmp_path / "p", progress=False)
    assert str(exc.value) == f"{tmp_path / 'junk.pt'} is not a readable torch checkpoint (UnpicklingError)"
    with pytest.raises(HaposeError) as exc:
        run_predict(sample_store, tiny_checkpoint, tmp_path / "p", sequences=["09"], progress=False)
    assert str(exc.value) == f"{sample_store} has no sequence 09; it holds: 00, 03, 05, 07"


@pytest.mark.kitti
def test_prediction_samples_within_the_models_range(sample_store):
    from hapose.model import ModelConfig, ScanSampler
    from hapose.pipelines.predict import read_sampled_scans

    idx = np.arange(3)
    sampler = lambda **s: ScanSampler(ModelConfig.model_validate({"sampling": {"num_points": 64, **s}}))  # noqa: E731
    whole = read_sampled_scans(str(sample_store), "07", idx, sampler(), num_workers=0).points
    near = read_sampled_scans(str(sample_store), "07", idx, sampler(max_range=15.0), num_workers=0).points
    assert near.shape == whole.shape == (3, 64, 6)
    r_whole, r_near = np.linalg.norm(whole[..., :3], axis=-1), np.linalg.norm(near[..., :3], axis=-1)
    assert r_near.max() < 15.0 < r_whole.max()
