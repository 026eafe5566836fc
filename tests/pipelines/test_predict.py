"""Prediction: the files written, the same poses for the same inputs, sampling, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hapose.errors import ConfigError, HaposeError
from hapose.pipelines.predict import PredictConfig, run_predict
from hapose.trajectories import read_kitti_poses


@pytest.fixture(scope="module")
def tiny_checkpoint(sample_store, tmp_path_factory):
    from drives import train_tiny_checkpoint

    return train_tiny_checkpoint(sample_store, tmp_path_factory.mktemp("run"), window=4)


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
    assert run["parameters"] == {
        "window": 4,
        "stride": 3,
        "batch_size": 3,
        "device": "cpu",
        "stitch": "chain",
        "seed": 0,
        "passes": 1,
        "refine": None,
        "sampling": {
            "num_points": 32,
            "method": "random",
            "pool": 4,
            "voxel": 3.0,
            "max_range": None,
            "reference_points": 1024,
        },
    }
    assert run["method"] == "hapose" and run["frame"].startswith("KITTI camera 0: ")
    assert run["sequences"]["00"]["windows"] == 4  # starts 0, 3, 6, 7
    assert run["store_fingerprint"] == run["trained_on_store"]
    assert report.scans == 21
    # Same inputs, same bytes.
    run_predict(
        sample_store,
        tiny_checkpoint,
        tmp_path / "again",
        sequences=["00", "07"],
        config=PredictConfig(batch_size=3),
        num_workers=0,
        progress=False,
    )
    assert (tmp_path / "again" / "00.txt").read_bytes() == (out / "00.txt").read_bytes()
    # Other batches, the same poses: the sampled points depend on the window, not on its batch (the
    # bytes may differ in the last digits, as CPU kernels sum batches of other shapes in another order).
    run_predict(
        sample_store,
        tiny_checkpoint,
        tmp_path / "b2",
        sequences=["00"],
        config=PredictConfig(batch_size=2),
        num_workers=0,
        progress=False,
    )
    np.testing.assert_allclose(read_kitti_poses(tmp_path / "b2" / "00.txt"), T, atol=1e-6)


@pytest.mark.kitti
def test_refine_icp_brings_a_poor_network_to_the_scans(sample_store, tiny_checkpoint, tmp_path):
    """The tiny network (3 training steps) is metres off; ICP on the stored scans from its poses,
    then the drive's pose graph, lands within centimetres of KITTI's GT on the real sample."""
    from hapose.eval.metrics import window_ape
    from hapose.registration.refine import RefineConfig

    opts = dict(sequences=["03", "05", "07"], num_workers=0, progress=False)
    run_predict(sample_store, tiny_checkpoint, tmp_path / "net", **opts)
    run_predict(sample_store, tiny_checkpoint, tmp_path / "icp", config=PredictConfig(refine=RefineConfig()), **opts)
    from hapose.store import PoseStore
    from hapose.trajectories import velo_to_kitti_camera

    store = PoseStore(sample_store)
    for name, bound in (("03", 0.15), ("05", 0.06), ("07", 0.05)):
        seq = store.sequence(name)
        gt = velo_to_kitti_camera(seq.poses_velo, seq.T_cam0_velo)
        net = window_ape(read_kitti_poses(tmp_path / "net" / f"{name}.txt"), gt)
        icp = window_ape(read_kitti_poses(tmp_path / "icp" / f"{name}.txt"), gt)
        assert icp[0] < bound and icp[1] < 0.004, (name, icp)
        assert net[0] > 3 * icp[0], (name, net, icp)
    run = json.loads((tmp_path / "icp" / "run.json").read_text())
    assert run["parameters"]["refine"] == RefineConfig().model_dump(mode="json")
    info = run["sequences"]["07"]
    assert info["refine"]["pairs"] == 23 and info["refine"]["pairs_accepted"] == 23  # offsets 1, 2, 4
    assert info["refine"]["ground"] is True  # the default preset keeps it
    assert info["refine_seconds_per_window"] > 0
    assert info["seconds_per_window"] > info["refine_seconds_per_window"]


@pytest.mark.kitti
def test_predict_bad_input(sample_store, tiny_checkpoint, tmp_path):
    for options, line in (
        ({"window": 5}, "--window 5: the checkpoint was trained on windows of 4; use 2 to 4"),
        ({"stride": 4}, "--stride 4: consecutive windows must share a scan; use 1 to 3 for windows of 4"),
        ({"window": 0}, "--window 0: the checkpoint was trained on windows of 4; use 2 to 4"),
        ({"stride": 0}, "--stride 0: consecutive windows must share a scan; use 1 to 3 for windows of 4"),
    ):
        with pytest.raises(ConfigError) as exc:
            run_predict(sample_store, tiny_checkpoint, tmp_path / "p", config=PredictConfig(**options), progress=False)
        assert str(exc.value) == line
    with pytest.raises(HaposeError) as exc:
        run_predict(sample_store, tmp_path / "none.pt", tmp_path / "p", progress=False)
    assert str(exc.value) == f"{tmp_path / 'none.pt'} does not exist; expected a checkpoint written by 'hapose train'"
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(HaposeError) as exc:
        run_predict(sample_store, tmp_path / "junk.pt", tmp_path / "p", progress=False)
    assert str(exc.value) == f"{tmp_path / 'junk.pt'} is not a readable torch checkpoint (not a file torch.save wrote)"
    with pytest.raises(HaposeError) as exc:
        run_predict(sample_store, tiny_checkpoint, tmp_path / "p", sequences=["09"], progress=False)
    assert str(exc.value) == f"{sample_store} has no sequence 09; it holds: 00, 03, 05, 07"


@pytest.mark.kitti
def test_prediction_samples_within_the_models_range(sample_store):
    from hapose.model import ModelConfig, ScanSampler
    from hapose.pipelines.predict import read_sequence
    from hapose.store import PoseStore

    idx = np.arange(3)
    seq = PoseStore(sample_store).sequence("07")
    sampler = lambda **s: ScanSampler(ModelConfig.model_validate({"sampling": {"num_points": 64, **s}}))  # noqa: E731
    whole = read_sequence(seq, idx, sampler(), num_workers=0).samples[0].points
    near = read_sequence(seq, idx, sampler(max_range=15.0), num_workers=0).samples[0].points
    assert near.shape == whole.shape == (3, 64, 6)
    r_whole, r_near = np.linalg.norm(whole[..., :3], axis=-1), np.linalg.norm(near[..., :3], axis=-1)
    assert r_near.max() < 15.0 < r_whole.max()


@pytest.mark.kitti
def test_passes_average_mirrored_passes_and_point_samples(sample_store, tiny_checkpoint):
    from hapose.geometry import nearest_rigid
    from hapose.model import ScanSampler, read_checkpoint
    from hapose.model.sampling import MIRROR
    from hapose.pipelines.predict import predict_windows, read_sequence
    from hapose.store import PoseStore

    ckpt = read_checkpoint(tiny_checkpoint)
    model, sampler = ckpt.load_model(), ScanSampler(ckpt.model_config)
    idx = np.arange(10)
    seq = PoseStore(sample_store).sequence("07")
    first, second = read_sequence(seq, idx, sampler, samples=2, num_workers=0).samples
    (one,) = read_sequence(seq, idx, sampler, num_workers=0).samples
    np.testing.assert_array_equal(first.points, one.points)  # sample 0 is the one-pass sample
    assert not np.array_equal(first.points, second.points)

    def run(scans, passes=1):
        return np.stack(predict_windows(model, scans, 4, 3, passes=passes)[1])

    plain, mirrored = run(first), MIRROR @ run(first.mirrored()) @ MIRROR
    np.testing.assert_allclose(run(first, passes=2), nearest_rigid((plain + mirrored) / 2), atol=1e-9)
    other, other_mirrored = run(second), MIRROR @ run(second.mirrored()) @ MIRROR
    np.testing.assert_allclose(run([first, second], passes=4),
                               nearest_rigid((plain + mirrored + other + other_mirrored) / 4), atol=1e-9)
    assert np.abs(run([first, second], passes=4) - plain).max() > 1e-4
    with pytest.raises(ValueError, match="^3 passes read 2 point samples of each scan; 1 given$"):
        run([first], passes=3)


def _trained_on(ckpt_path, tmp_path, name, **sections):
    """A copy of a checkpoint that says its training store was preprocessed with ``sections``
    changed (``{"voxel": {"size": 0.5}}``)."""
    import torch

    ckpt = torch.load(ckpt_path, weights_only=False)
    cfg = ckpt["preprocess_config"]
    ckpt["preprocess_config"] = {**cfg, **{k: {**cfg[k], **v} for k, v in sections.items()}}
    torch.save(ckpt, tmp_path / name)
    return tmp_path / name


@pytest.mark.kitti
def test_predict_refuses_a_store_preprocessed_otherwise_unless_allowed(sample_store, tiny_checkpoint, tmp_path,
                                                                      caplog):
    import torch

    from hapose.errors import StoreMismatchError
    from hapose.preprocess import load_preprocess_config

    opts = dict(sequences=["07"], num_workers=0, progress=False)
    run = json.loads((run_predict(sample_store, tiny_checkpoint, tmp_path / "same", **opts).out_dir / "run.json")
                     .read_text())
    assert run["preprocess_check"] == "same" and "preprocess_mismatch" not in run
    # Store layout, the subsample's seed and a disabled step's parameters are not what a model depends on.
    ck = _trained_on(tiny_checkpoint, tmp_path, "layout.pt", store={"scans_per_shard": 16, "codec": "blosc-lz4"},
                     padding={"seed": 3})
    run_predict(sample_store, ck, tmp_path / "layout", **opts)

    ck = _trained_on(tiny_checkpoint, tmp_path, "voxel.pt", voxel={"size": 0.5}, padding={"max_points": 4096})
    with pytest.raises(StoreMismatchError) as exc:
        run_predict(sample_store, ck, tmp_path / "p", **opts)
    assert str(exc.value) == (
        f"{ck} was trained on a store preprocessed otherwise than {sample_store} (padding.max_points is 4096 in "
        "training, 8192 here; voxel.size is 0.5 in training, 0.4 here); preprocess the drives into a new store "
        "with the training store's config in a --config file (no preset has it; 'hapose inspect --json' prints it), "
        "or pass --allow-config-mismatch to predict anyway"
    )
    assert not (tmp_path / "p").exists()  # refused before anything is written
    # A checkpoint of a store of the sim preset (the fast one without the KITTI correction) names the preset.
    sim = torch.load(tiny_checkpoint, weights_only=False)
    sim["preprocess_config"] = load_preprocess_config("sim").model_dump(mode="json")
    torch.save(sim, tmp_path / "sim.pt")
    with pytest.raises(StoreMismatchError) as exc:
        run_predict(sample_store, tmp_path / "sim.pt", tmp_path / "p", **opts)
    assert str(exc.value) == (
        f"{tmp_path / 'sim.pt'} was trained on a store preprocessed otherwise than {sample_store} "
        "(correction.kitti_vertical_angle is False in training, True here); preprocess the drives into a new store "
        "with 'hapose preprocess --config sim' (the training store's config), or pass --allow-config-mismatch to "
        "predict anyway"
    )

    with caplog.at_level("WARNING"):
        run_predict(sample_store, ck, tmp_path / "allowed", allow_config_mismatch=True, **opts)
    assert (
        f"{ck} was trained on a store preprocessed otherwise than {sample_store} (padding.max_points is 4096 in "
        "training, 8192 here; voxel.size is 0.5 in training, 0.4 here); predicting anyway (--allow-config-mismatch)"
    ) in caplog.messages
    run = json.loads((tmp_path / "allowed" / "run.json").read_text())
    assert run["preprocess_check"] == "mismatch allowed"
    assert run["preprocess_mismatch"] == {"padding.max_points": {"checkpoint": 4096, "store": 8192},
                                          "voxel.size": {"checkpoint": 0.5, "store": 0.4}}
    # the same poses as the checkpoint it was copied from: only the check differs
    assert (tmp_path / "allowed" / "07.txt").read_bytes() == (tmp_path / "same" / "07.txt").read_bytes()


@pytest.mark.kitti
def test_predict_needs_a_complete_sequence(tiny_checkpoint, tmp_path):
    from hapose.errors import StoreError
    from hapose.preprocess import load_preprocess_config
    from hapose.store import SequenceMeta, StoreWriter

    writer = StoreWriter(tmp_path / "s.zarr", load_preprocess_config("fast"))
    with pytest.raises(StoreError) as exc:
        run_predict(tmp_path / "s.zarr", tiny_checkpoint, tmp_path / "p", progress=False)
    assert str(exc.value) == f"{tmp_path / 's.zarr'} holds no sequence; run 'hapose preprocess' first"
    for name in ("00", "07"):  # an interrupted preprocess: planned, no shard written
        writer.plan_sequence(SequenceMeta(name, np.arange(3), np.arange(3) * 0.1, np.eye(4), None, "sha256:x"))
    with pytest.raises(StoreError) as exc:
        run_predict(tmp_path / "s.zarr", tiny_checkpoint, tmp_path / "p", progress=False)
    assert str(exc.value) == (
        f"{tmp_path / 's.zarr'} holds no complete sequence (incomplete: 00, 07); re-run 'hapose preprocess' with "
        "the same arguments to finish them"
    )
    assert not (tmp_path / "p").exists()


def test_predict_config_from_a_file_options_and_set(tmp_path):
    from pydantic import ValidationError

    from hapose.pipelines.predict import predict_config
    from hapose.registration.refine import RefineConfig

    assert predict_config() == PredictConfig()
    (tmp_path / "p.yaml").write_text("predict:\n  stride: 3\n  stitch: graph\n  refine:\n    max_distance: 0.8\n")
    cfg = predict_config(config_file=tmp_path / "p.yaml")
    assert (cfg.stride, cfg.stitch, cfg.refine) == (3, "graph", RefineConfig(max_distance=0.8))
    # the options over the file, --refine keeps the file's refinement settings, --set over both
    cfg = predict_config({"stride": 2}, refine="icp", config_file=tmp_path / "p.yaml",
                         set_options=["refine.offsets=[1, 4]", "passes=3"])
    assert (cfg.stride, cfg.passes) == (2, 3)
    assert cfg.refine == RefineConfig(max_distance=0.8, offsets=(1, 4))
    assert predict_config(refine="none", config_file=tmp_path / "p.yaml").refine is None
    # a refine key turns the refinement on with its defaults for the rest
    assert predict_config(set_options=["refine.tolerance=1e-5"]).refine == RefineConfig(tolerance=1e-5)
    assert predict_config(refine="icp").refine == RefineConfig()
    for kwargs, line in (
        ({"options": {"stitch": "tree"}}, "--stitch 'tree': expected chain or graph"),
        ({"refine": "gicp"}, "--refine 'gicp': expected none or icp"),
        ({"options": {"batch_size": 0}}, "predict options: batch_size: Input should be greater than or equal to 1"),
        ({"set_options": ["refine.offsets=[2]"]},
         "--set refine.offsets=[2]: refine.offsets: Value error, offsets are scan distances >= 1 and must include 1 "
         "(the consecutive pairs)"),
        ({"set_options": ["refine.radius=2"]},
         "--set refine.radius=2: unknown key refine.radius; refine has: " + ", ".join(RefineConfig.model_fields)),
    ):
        with pytest.raises(ConfigError) as exc:
            predict_config(**kwargs)
        assert str(exc.value) == line
    (tmp_path / "bad.yaml").write_text("predict:\n  windows: 4\n")
    with pytest.raises(ConfigError) as exc:
        predict_config(config_file=tmp_path / "bad.yaml")
    assert str(exc.value) == f"{tmp_path / 'bad.yaml'}: windows: Extra inputs are not permitted"
    (tmp_path / "typo.yaml").write_text("predict:\n  stride: 2\nrefin:\n  max_distance: 0.8\ntrain:\n  steps: 3\n")
    with pytest.raises(ConfigError) as exc:
        predict_config(config_file=tmp_path / "typo.yaml")
    assert str(exc.value) == (f"{tmp_path / 'typo.yaml'}: unknown section refin; expected predict (beside "
                              "preprocess, model, train, which other commands read)")
    (tmp_path / "list.yaml").write_text("predict: [1, 2]\n")
    with pytest.raises(ConfigError) as exc:
        predict_config(config_file=tmp_path / "list.yaml")
    assert str(exc.value) == f"{tmp_path / 'list.yaml'}: predict must hold a mapping of config keys, found list"
    for path, what in ((tmp_path / "none.yaml", "does not exist"), (tmp_path, "is a folder")):
        with pytest.raises(ConfigError) as exc:
            predict_config(config_file=path)
        assert str(exc.value) == f"{path} {what}; expected a YAML file with a predict: section (docs/prediction.md)"
    # --loops sets the refinement's loop closure, over the file's; it needs the refinement on
    (tmp_path / "l.yaml").write_text("predict:\n  refine:\n    loops:\n      stride: 5\n")
    cfg = predict_config(refine="icp", config_file=tmp_path / "l.yaml", loops="off")
    assert (cfg.refine.loops.enabled, cfg.refine.loops.stride) == (False, 5)
    assert predict_config(refine="icp", loops="on").refine.loops.enabled
    assert predict_config(refine="icp").refine.loops.enabled  # on by default
    assert not predict_config(set_options=["refine.loops.enabled=false"]).refine.loops.enabled
    # a --set key under refine turns the refinement on, so --loops applies to it
    assert not predict_config(set_options=["refine.max_distance=0.8"], loops="off").refine.loops.enabled
    # a file whose refine: is not a mapping is its own line, with --loops as without
    (tmp_path / "s.yaml").write_text("predict:\n  refine: icp\n")
    with pytest.raises(ConfigError, match="^" + str(tmp_path / "s.yaml")):
        predict_config(config_file=tmp_path / "s.yaml", loops="off")
    for kwargs, line in (({"loops": "off"}, "--loops off sets the refinement's loop closure: give --refine icp too"),
                         ({"refine": "icp", "loops": "yes"}, "--loops 'yes': expected on or off")):
        with pytest.raises(ConfigError) as exc:
            predict_config(**kwargs)
        assert str(exc.value) == line
    # --refine is checked before the other options, as the command line did
    with pytest.raises(ConfigError, match="^--refine 'x': expected none or icp$"):
        predict_config({"stitch": "tree"}, refine="x")
    # the section's fixed choices are Literals: pydantic refuses another before any work
    with pytest.raises(ValidationError):
        PredictConfig(stitch="tree")


def test_workers_read_a_zip_store_each_through_its_own_file(tmp_path):
    """Two DataLoader workers reading a zip store of more than one batch (64 scans): each opens the
    store in its own process, so no read is taken for damage (a zip file's offset shared by forked
    readers gave BadZipFile and zstd errors)."""
    import zipfile

    from drives import write_tiny_store

    from hapose.model import ModelConfig, ScanSampler
    from hapose.pipelines.predict import read_sequence
    from hapose.store import PoseStore

    folder = write_tiny_store(tmp_path / "s.zarr", sequences=("00",), num_scans=150, rows=48)
    archive = tmp_path / "s.zip"
    with zipfile.ZipFile(archive, "w") as zf:
        for path in sorted(folder.rglob("*")):
            if path.is_file() and not path.name.startswith("."):
                zf.write(path, path.relative_to(folder).as_posix())
    sampler = ScanSampler(ModelConfig.model_validate({"sampling": {"num_points": 32}}))
    idx = np.arange(150)
    channels = PoseStore(folder).channels
    local = read_sequence(PoseStore(folder).sequence("00"), idx, sampler, registration_channels=channels,
                          num_workers=0)
    zipped = read_sequence(PoseStore(archive).sequence("00"), idx, sampler, registration_channels=channels,
                           num_workers=2)
    np.testing.assert_array_equal(zipped.indices, idx)
    np.testing.assert_array_equal(zipped.samples[0].points, local.samples[0].points)
    assert all(np.array_equal(a, b) for a, b in zip(zipped.registration_rows, local.registration_rows))
