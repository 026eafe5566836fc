"""The model that ships inside the package: its file, what it records, and `hapose predict`
with it on the real sample (07 was held out of its training) and on a simulated drive."""

from __future__ import annotations

import hashlib
import json

import pytest
from typer.testing import CliRunner

from hapose.cli.app import app
from hapose.model import ModelConfig
from hapose.model.checkpoint import BUNDLED_NAME, bundled_checkpoint, read_bundled_checkpoint

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


def test_the_bundled_model_ships_small_and_records_its_training():
    from hapose.config import PRESET_DIR, load_yaml_mapping
    from hapose.preprocess.config import model_input_differences, preset_for

    res = bundled_checkpoint()
    assert res.is_file()
    assert len(res.read_bytes()) < 20 * 2**20
    ckpt = read_bundled_checkpoint()
    assert ckpt.sha256 == "sha256:" + hashlib.sha256(res.read_bytes()).hexdigest()
    assert (ckpt.source, ckpt.label) == (f"bundled:{BUNDLED_NAME}", f"the bundled model {BUNDLED_NAME}")
    assert ckpt.state["inference_only"] is True and ckpt.state["ema"] is None and "optimizer" not in ckpt.state
    # the cpu preset's network, trained on stores of the default preprocessing preset
    assert ckpt.model_config.model_dump() == ModelConfig.model_validate(
        load_yaml_mapping(PRESET_DIR / "cpu.yaml")["model"]).model_dump()
    assert preset_for(ckpt.preprocess_config) == "fast"
    fast = load_yaml_mapping(PRESET_DIR / "fast.yaml")["preprocess"]
    assert not model_input_differences(ckpt.preprocess_config, fast)
    assert ckpt.channels == ["x", "y", "z", "nx", "ny", "nz", "reflectance"]


@pytest.mark.kitti
def test_predict_with_the_bundled_model_then_refined(sample_store, tmp_path):
    from hapose.eval.metrics import window_ape
    from hapose.registration.quality import COLUMNS
    from hapose.store import PoseStore
    from hapose.trajectories import read_kitti_poses, read_quality, velo_to_kitti_camera

    r = invoke("predict", sample_store, tmp_path / "net", "--sequences", "07", "--quiet")
    assert r.exit_code == 0, r.output
    r = invoke("predict", sample_store, tmp_path / "icp", "--sequences", "07", "--refine", "icp", "--quiet")
    assert r.exit_code == 0, r.output
    # the refinement's line: the 9 steps from the network, none weak, no revisit in 10 scans
    assert "  refined: steps from 9 network; no scan weakly registered; 0 loops closed of 0 candidates\n" in r.stdout
    quality = read_quality(tmp_path / "icp" / "07.quality.csv")
    assert list(quality) == list(COLUMNS) and quality["frame"].tolist() == list(range(10))
    assert quality["guess"].tolist() == ["origin"] + ["network"] * 9
    assert quality["registered"].tolist() == [1] * 10 and quality["weak"].tolist() == [0] * 10
    assert (quality["fitness"][1:] > 0.5).all() and (quality["weakest"][1:] > 0.01).all()
    run = json.loads((tmp_path / "icp" / "run.json").read_text())
    assert run["sequences"]["07"]["refine"]["guesses_won"] == {"network": 9}
    assert run["checkpoint"] == f"bundled:{BUNDLED_NAME}"
    assert run["checkpoint_sha256"] == read_bundled_checkpoint().sha256
    assert run["preprocess_check"] == "same"
    seq = PoseStore(sample_store).sequence("07")
    gt = velo_to_kitti_camera(seq.poses_velo, seq.T_cam0_velo)
    net = window_ape(read_kitti_poses(tmp_path / "net" / "07.txt"), gt)
    icp = window_ape(read_kitti_poses(tmp_path / "icp" / "07.txt"), gt)
    # 07 frames 0-9, never trained on: the network alone (0.290 m / 0.0177 rad when the model
    # shipped) well below the identity guess (0.597 m / 0.0562 rad), refined within centimetres
    assert net[0] < 0.4 and net[1] < 0.025, net
    assert icp[0] < 0.05 and icp[1] < 0.003, icp


@pytest.mark.kitti
def test_the_bundled_model_refuses_a_store_of_another_preset(kitti_sample, tmp_path):
    from hapose.pipelines.preprocess import run_preprocess
    from hapose.preprocess import load_preprocess_config

    store = tmp_path / "sim.zarr"
    run_preprocess(kitti_sample, store, config=load_preprocess_config("sim"), sequences=["07"], workers=1,
                   progress=False)
    r = invoke("predict", store, tmp_path / "p", "--quiet")
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: the bundled model {BUNDLED_NAME} was trained on a store preprocessed otherwise than {store} "
        "(correction.kitti_vertical_angle is True in training, False here); preprocess the drives into a new store "
        "with 'hapose preprocess --config fast' (the training store's config), or pass --allow-config-mismatch to "
        "predict anyway\n"
    )
    assert not (tmp_path / "p").exists()


def test_predict_cli_errors(tmp_path, monkeypatch):
    r = invoke("predict", tmp_path / "s.zarr", tmp_path / "p", "--refine", "gicp", "--quiet")
    assert r.exit_code == 2
    assert r.stderr == "error: --refine 'gicp': expected none or icp\n"
    import hapose.model.checkpoint as ck

    monkeypatch.setattr(ck, "bundled_checkpoint", lambda: tmp_path / "gone" / BUNDLED_NAME)
    with pytest.raises(ck.CheckpointNotFoundError) as exc:
        read_bundled_checkpoint()
    assert str(exc.value) == (
        f"the bundled model {BUNDLED_NAME} is missing from this hapose install ({tmp_path / 'gone' / BUNDLED_NAME}); "
        "reinstall hapose, or pass --checkpoint FILE"
    )


def test_the_package_data_includes_the_model():
    from pathlib import Path

    import tomllib

    pyproject = tomllib.loads((Path(__file__).resolve().parents[2] / "pyproject.toml").read_text())
    assert "model/pretrained/*.pt" in pyproject["tool"]["setuptools"]["package-data"]["hapose"]
