"""Checkpoint files: reading, writing, errors, and the checkpoints of the flat config of earlier
versions (tests/data/legacy_checkpoints, made by the trainer of commit aa1fc9e)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
import torch

from hapose.errors import CheckpointError, CheckpointNotFoundError, HaposeError
from hapose.model import HAPoseNet, ModelConfig, read_checkpoint, write_checkpoint
from hapose.model.checkpoint import FORMAT_VERSION, file_sha256
from hapose.model.config import from_flat_config, is_flat_config

LEGACY = Path(__file__).resolve().parents[1] / "data" / "legacy_checkpoints"


def test_legacy_checkpoints_load_with_their_options_in_sections():
    cpu = read_checkpoint(LEGACY / "cpu_like.pt")
    assert cpu.state["format_version"] == FORMAT_VERSION and cpu.step == 3
    cfg = cpu.model_config
    assert (cfg.sampling.num_points, cfg.sampling.method, cfg.sampling.voxel) == (64, "voxel", 2.0)
    assert (cfg.encoder.k, cfg.encoder.channels, cfg.decoder.hidden) == (8, (16, 16), (32, 16))
    ext = cfg.extensions
    assert (ext.cross_scan.reference, ext.cross_scan.k, ext.cross_scan.channels, ext.cross_scan.reference_points) == (
        "previous", 4, 8, 256)
    assert ext.mean_pool and ext.decoder_steps == "incremental" and ext.decoder_difference is None
    other = read_checkpoint(LEGACY / "variants.pt").model_config
    assert (other.sampling.method, other.sampling.pool, other.sampling.max_range) == ("farthest", 2, 30.0)
    assert other.encoder.use_reflectance and other.in_channels == 7
    assert (other.attention.top_s, other.attention.scan_attention, other.attention.dropout) == (2, "full", 0.1)
    assert other.decoder.rotation == "9d"
    e = other.extensions
    assert (e.cross_scan.reference, e.cross_scan.k, e.cross_scan.scale, e.cross_scan.reference_points) == (
        "first",
        2,
        3.0,
        0,
    )
    assert e.decoder_difference.scale == 5.0 and (e.first_graph, e.encoder_norm) == ("xyz", "point")
    assert other.reference_points == 0 and cfg.reference_points == 256


@pytest.mark.kitti
@pytest.mark.parametrize("name", ["cpu_like", "variants"])
@pytest.mark.parametrize("stitch", ["chain", "graph"])
def test_legacy_checkpoints_predict_the_poses_they_predicted(sample_store, tmp_path, name, stitch, caplog):
    import json

    from hapose.pipelines.predict import PredictConfig, run_predict
    from hapose.trajectories import read_kitti_poses

    expected = np.load(LEGACY / "expected_poses.npz")[f"{name}_{stitch}"]
    out = tmp_path / "pred"
    caplog.set_level("WARNING")
    run_predict(
        sample_store,
        LEGACY / f"{name}.pt",
        out,
        sequences=["07"],
        num_workers=0,
        progress=False,
        config=PredictConfig(window=5, stride=2, stitch=stitch, device="cpu"),
    )
    got = read_kitti_poses(out / "07.txt")
    assert np.abs(expected[1:, :3, 3]).max() > 0.05  # the networks predict motion, not the identity
    np.testing.assert_allclose(got, expected, atol=1e-6, rtol=0)
    # They record no preprocessing config: accepted, with a warning that it could not be checked.
    assert caplog.messages == [
        f"{LEGACY / (name + '.pt')} records no preprocessing config (an older checkpoint): {sample_store} could not "
        "be checked against the preprocessing of its training store"
    ]
    run = json.loads((out / "run.json").read_text())
    assert run["preprocess_check"] == "not made: the checkpoint records no preprocessing config"


def test_flat_config_translation_covers_every_flat_key():
    flat = {
        "num_points": 64,
        "sample_range": 20.0,
        "sampling": "farthest",
        "sampling_pool": 3,
        "sampling_voxel": 2.5,
        "window": 6,
        "use_reflectance": True,
        "xyz_scale": 10.0,
        "normal_lift": [8, 16],
        "dgcnn_k": 8,
        "first_graph": "xyz",
        "encoder_norm": "none",
        "cross_scan": "first",
        "cross_k": 3,
        "cross_channels": 16,
        "cross_scale": 1.5,
        "cross_points": 128,
        "dgcnn_channels": [16, 32],
        "embed_dim": 32,
        "point_heads": 2,
        "point_layers": 1,
        "point_ff": 64,
        "mean_pool": True,
        "top_s": 2,
        "scan_heads": 2,
        "scan_layers": 1,
        "scan_ff": 64,
        "scan_attention": "full",
        "decoder_hidden": [32, 16],
        "decoder_difference": True,
        "difference_scale": 4.0,
        "decoder_steps": "incremental",
        "rotation": "9d",
        "translation_scale": 5.0,
        "dropout": 0.2,
    }
    assert is_flat_config(flat) and not is_flat_config(ModelConfig().model_dump(mode="json"))
    cfg = ModelConfig.model_validate(from_flat_config(flat))
    assert cfg.model_dump(mode="json") == {
        "window": 6,
        "sampling": {"num_points": 64, "method": "farthest", "pool": 3, "voxel": 2.5, "max_range": 20.0},
        "encoder": {
            "use_reflectance": True,
            "xyz_scale": 10.0,
            "normal_lift": [8, 16],
            "k": 8,
            "channels": [16, 32],
            "embed_dim": 32,
        },
        "attention": {
            "point_heads": 2,
            "point_layers": 1,
            "point_ff": 64,
            "top_s": 2,
            "scan_heads": 2,
            "scan_layers": 1,
            "scan_ff": 64,
            "scan_attention": "full",
            "dropout": 0.2,
        },
        "decoder": {"hidden": [32, 16], "rotation": "9d", "translation_scale": 5.0},
        "extensions": {
            "cross_scan": {"reference": "first", "k": 3, "channels": 16, "scale": 1.5, "reference_points": 128},
            "mean_pool": True,
            "decoder_steps": "incremental",
            "decoder_difference": {"scale": 4.0},
            "first_graph": "xyz",
            "encoder_norm": "none",
        },
    }
    # The flat defaults: the paper's network, no extension.
    assert (
        ModelConfig.model_validate(from_flat_config({"cross_scan": "none", "decoder_difference": False}))
        == ModelConfig()
    )


def test_a_written_checkpoint_reads_back(tmp_path):
    cfg = ModelConfig.model_validate(
        {
            "sampling": {"num_points": 32},
            "encoder": {"k": 4, "channels": [8], "embed_dim": 16, "normal_lift": [4, 4]},
            "attention": {"point_layers": 0, "scan_layers": 1, "scan_ff": 16, "scan_heads": 2, "point_heads": 2},
            "decoder": {"hidden": [8, 8]},
            "window": 3,
        }
    )
    torch.manual_seed(0)
    net = HAPoseNet(cfg)
    path = write_checkpoint(
        tmp_path / "a.pt",
        {"config": {"model": cfg.model_dump(mode="json")}, "step": 7, "model": net.state_dict(), "ema": None,
         "store_fingerprint": "sha256:s"},
    )
    assert not (tmp_path / "a.pt.tmp").exists()
    ckpt = read_checkpoint(path)
    assert ckpt.state["format"] == "hapose-checkpoint" and ckpt.state["format_version"] == FORMAT_VERSION
    assert (ckpt.step, ckpt.source, ckpt.label, ckpt.sha256) == (7, str(path), str(path), file_sha256(path))
    assert ckpt.sha256 == "sha256:" + hashlib.sha256(path.read_bytes()).hexdigest()
    assert (ckpt.preprocess_config, ckpt.channels, ckpt.set_options) == (None, [], [])
    x = torch.randn(1, 3, 32, 6)
    torch.testing.assert_close(ckpt.load_model()(x), net.eval()(x))


def test_checkpoint_errors(tmp_path):
    with pytest.raises(CheckpointNotFoundError) as exc:
        read_checkpoint(tmp_path / "none.pt")
    assert str(exc.value) == f"{tmp_path / 'none.pt'} does not exist; expected a checkpoint written by 'hapose train'"
    assert isinstance(exc.value, FileNotFoundError) and isinstance(exc.value, HaposeError)
    with pytest.raises(CheckpointError) as exc:
        read_checkpoint(tmp_path)
    assert str(exc.value) == f"{tmp_path} is a directory; expected a checkpoint file written by 'hapose train'"
    (tmp_path / "text.pt").write_text("hello")
    with pytest.raises(CheckpointError, match=r"text.pt is not a readable torch checkpoint \(not a file torch.save "
                                              r"wrote\)$"):
        read_checkpoint(tmp_path / "text.pt")
    torch.save({"weights": 1}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError) as exc:
        read_checkpoint(tmp_path / "other.pt")
    assert str(exc.value) == f"{tmp_path / 'other.pt'} is not a hapose checkpoint" and isinstance(exc.value, ValueError)
    torch.save({"format": "hapose-checkpoint", "format_version": 99}, tmp_path / "new.pt")
    with pytest.raises(CheckpointError) as exc:
        read_checkpoint(tmp_path / "new.pt")
    assert (
        str(exc.value) == f"{tmp_path / 'new.pt'} has checkpoint format 99; this hapose reads up to 2: upgrade hapose"
    )
    torch.save(
        {"format": "hapose-checkpoint", "format_version": 2, "config": {"model": {"encoder": {"k": 0}}}},
        tmp_path / "bad.pt",
    )
    with pytest.raises(CheckpointError) as exc:
        read_checkpoint(tmp_path / "bad.pt")
    assert str(exc.value) == (
        f"{tmp_path / 'bad.pt'}: model config: encoder.k: Input should be greater than or equal to 1"
    )


def test_a_checkpoint_file_takes_the_umask(tmp_path, umask_027):
    import stat

    path = write_checkpoint(tmp_path / "a.pt", {"config": {"model": ModelConfig().model_dump(mode="json")}})
    assert stat.S_IMODE(path.stat().st_mode) == umask_027


class _Payload:
    """A pickle that would create a file when unpickled with the full unpickler."""

    def __init__(self, target: Path):
        self.target = target

    def __reduce__(self):
        return (Path.touch, (self.target,))


def test_a_checkpoint_is_read_as_data_and_never_runs_code(tmp_path):
    target = tmp_path / "created-by-the-pickle"
    torch.save({"format": "hapose-checkpoint", "format_version": 2, "step": _Payload(target)}, tmp_path / "evil.pt")
    with pytest.raises(CheckpointError) as exc:
        read_checkpoint(tmp_path / "evil.pt")
    assert str(exc.value) == (f"{tmp_path / 'evil.pt'} is not a readable torch checkpoint (it holds objects other "
                              "than tensors and plain values, which hapose does not load: a checkpoint is data, not "
                              "code)")
    assert not target.exists()
    # the full unpickler would have run it: the test's payload is real
    torch.load(tmp_path / "evil.pt", weights_only=False)
    assert target.exists()


def _tiny_state(**changes):
    cfg = ModelConfig.model_validate({
        "sampling": {"num_points": 32},
        "encoder": {"k": 4, "channels": [8], "embed_dim": 16, "normal_lift": [4, 4]},
        "attention": {"point_layers": 0, "scan_layers": 1, "scan_ff": 16, "scan_heads": 2, "point_heads": 2},
        "decoder": {"hidden": [8, 8]}, "window": 3})
    torch.manual_seed(0)
    state = {"format": "hapose-checkpoint", "format_version": 2, "config": {"model": cfg.model_dump(mode="json")},
             "step": 3, "store_fingerprint": "sha256:s", "model": HAPoseNet(cfg).state_dict(), "ema": None}
    state.update(changes)
    return {k: v for k, v in state.items() if v is not ...}


def test_a_damaged_checkpoint_is_one_line_naming_what_is_wrong(tmp_path):
    good = _tiny_state()
    weights = good["model"]
    first = next(k for k, v in weights.items() if v.is_floating_point() and v.ndim >= 1)
    nan = {**weights, first: torch.full_like(weights[first], float("nan"))}
    shape = tuple(weights[first].shape)
    wrong_shape = {**weights, first: torch.zeros(shape[0] + 1, *shape[1:])}
    cases = {
        "no-config": (_tiny_state(config=...), "holds no model config (config.model); it is not a checkpoint "
                      "'hapose train' wrote, or it is damaged"),
        "no-model": (_tiny_state(model=...), "holds no weights (model: a state dict of tensors); it is damaged"),
        "version": (_tiny_state(format_version="2"), "has format_version '2'; expected a whole number"),
        "no-step": (_tiny_state(step=...), "has step None; expected the training step it was written at, a whole "
                    "number >= 0"),
        "no-store": (_tiny_state(store_fingerprint=...), "records no store_fingerprint (the training store's); it "
                     "is damaged"),
        "shape": (_tiny_state(model=wrong_shape), f"weight {first} has shape {(shape[0] + 1, *shape[1:])}; its model "
                  f"config makes it {shape}"),
        "nan": (_tiny_state(model=nan), f"weight {first} holds NaN or infinite values; the checkpoint is damaged "
                "(a run that diverged?)"),
        "missing": (_tiny_state(model={k: v for k, v in weights.items() if k != first}),
                    f"its weights do not fit its model config (lacks {first}; 1 missing, 0 unexpected)"),
        "extra": (_tiny_state(model={**weights, "head.extra": torch.zeros(2)}),
                  "its weights do not fit its model config (has head.extra, which its network does not; 0 missing, "
                  "1 unexpected)"),
    }
    for name, (state, line) in cases.items():
        path = tmp_path / f"{name}.pt"
        torch.save(state, path)
        with pytest.raises(CheckpointError) as exc:
            read_checkpoint(path)
        sep = ": " if line.startswith(("weight ", "its weights")) else " "
        assert str(exc.value) == f"{path}{sep}{line}", name
    torch.save(good, tmp_path / "good.pt")
    assert read_checkpoint(tmp_path / "good.pt").step == 3
