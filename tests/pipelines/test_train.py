"""The trainer: schedule, blind guesses, exact resume, metrics, bad input, and that it learns."""

from __future__ import annotations

import filecmp
import json
import shutil

import numpy as np
import pytest
import torch
import yaml

from hapose.config import PRESET_DIR
from hapose.errors import ConfigError, HaposeError, StoreError
from hapose.geometry import make_se3, rotation_about_axis
from hapose.model import read_checkpoint
from hapose.pipelines.train import TrainConfig, load_run_config, run_train
from hapose.pipelines.train.schedule import ema_decay_at, lr_factor
from hapose.pipelines.train.validation import blind_guesses, mean_motion

#: A tiny network without the cpu preset's extensions.
TINY_MODEL = {"window": 4, "sampling": {"num_points": 32},
              "encoder": {"k": 6, "normal_lift": [8, 8], "channels": [16], "embed_dim": 16},
              "attention": {"point_layers": 1, "point_ff": 32, "scan_layers": 1, "scan_ff": 32},
              "decoder": {"hidden": [16, 16]},
              "extensions": {"cross_scan": None, "mean_pool": False, "decoder_steps": "absolute"}}


def tiny(**train):
    base = dict(steps=4, batch_size=2, num_workers=0, log_every=1, val_every=2, checkpoint_every=2,
                val_sequences=["07"], val_windows=2, warmup_steps=1)
    return load_run_config("cpu", overrides={"model": TINY_MODEL, "train": {**base, **train}})


def test_lr_schedule_warms_up_then_decays_to_the_floor():
    cfg = TrainConfig(steps=110, warmup_steps=10, min_lr_ratio=0.1)
    assert lr_factor(0, cfg) == pytest.approx(0.1)
    assert lr_factor(9, cfg) == pytest.approx(1.0)
    assert lr_factor(10, cfg) == pytest.approx(1.0)
    assert lr_factor(60, cfg) == pytest.approx(0.55)
    assert lr_factor(110, cfg) == pytest.approx(0.1)


def test_mean_motion_and_blind_guesses():
    step = make_se3(rotation_about_axis(np.array([0, 0, 1.0]), 0.02), [1.0, 0.05, 0.0])
    traj = [np.eye(4)]
    for _ in range(20):
        traj.append(traj[-1] @ step)
    np.testing.assert_allclose(mean_motion([np.stack(traj)]), step, atol=1e-9)
    g = blind_guesses(step, 3)
    np.testing.assert_allclose(g["mean_motion"][2], step @ step, atol=1e-12)
    np.testing.assert_array_equal(g["identity"], np.tile(np.eye(4), (3, 1, 1)))


def test_presets():
    paper = load_run_config("paper")
    assert paper.model.sampling.num_points == 1024 and paper.model.window == 10
    att = paper.model.attention
    assert (att.point_heads, att.point_layers, att.scan_heads, att.scan_layers) == (4, 4, 4, 4)
    assert paper.model.extensions == type(paper.model.extensions)()  # the paper's network: no extension
    cpu = load_run_config("cpu")
    assert cpu.train.batch_size == 4 and cpu.model.window == 10
    assert cpu.model.extensions.cross_scan.reference_points == 1024 and cpu.train.augment.speed == 0.5
    # cpu-paper: the cpu preset's sizes, without what it adds to the paper
    plain = load_run_config("cpu-paper")
    assert plain.model.model_dump(exclude={"extensions"}) == cpu.model.model_dump(exclude={"extensions"})
    assert plain.model.extensions == paper.model.extensions and plain.train.augment.speed == 0.0
    assert plain.train.model_dump(exclude={"augment"}) == cpu.train.model_dump(exclude={"augment"})
    with pytest.raises(ConfigError) as exc:
        load_run_config("fast")
    assert str(exc.value) == (
        "fast is a preprocessing preset ('hapose preprocess --config fast'), not a training one; training presets: "
        "cpu, cpu-paper, paper"
    )
    with pytest.raises(ConfigError) as exc:
        load_run_config("nope")
    assert str(exc.value) == (
        "nope is neither a YAML file nor a training preset; training presets: cpu, cpu-paper, paper"
    )
    fast = PRESET_DIR / "fast.yaml"  # a file is read as it is: it lacks the sections
    with pytest.raises(ConfigError) as exc:
        load_run_config(str(fast))
    assert str(exc.value) == f"{fast} has no model and train sections; training presets: cpu, cpu-paper, paper"


def test_a_flat_model_config_is_read_as_sections_and_a_mixed_one_refused(tmp_path, caplog):
    old = tmp_path / "old.yaml"
    old.write_text("model:\n  num_points: 512\n  dgcnn_k: 16\n  cross_k: 8\n")
    with caplog.at_level("WARNING"):
        cfg = load_run_config("cpu", old)
    assert (cfg.model.sampling.num_points, cfg.model.encoder.k, cfg.model.extensions.cross_scan.k) == (512, 16, 8)
    cpu = load_run_config("cpu").model
    assert cfg.model.extensions.cross_scan.reference_points == 1024 and cfg.model.decoder == cpu.decoder
    assert f"{old}: the flat model config of earlier versions, read as " in caplog.text
    old.write_text("model:\n  num_points: 512\n  encoder:\n    k: 8\n")
    with pytest.raises(ConfigError) as exc:
        load_run_config("cpu", old)
    assert str(exc.value) == (
        f"{old}: model.num_points is now model.sampling.num_points "
        "(the model config has sections; see docs/training.md)"
    )
    old.write_text("model:\n  cross_points: 512\n  sampling:\n    method: voxel\n")
    with pytest.raises(ConfigError, match=r"model.cross_points is now model.extensions.cross_scan.reference_points"):
        load_run_config("cpu", old)
    old.write_text("model: 5\n")
    with pytest.raises(ConfigError) as exc:
        load_run_config("cpu", old)
    assert str(exc.value) == f"{old}: model must be a mapping of model options, found int"


def test_the_config_yaml_of_a_run_from_before_the_sections_loads_as_its_checkpoint_reads(tmp_path):
    """The run folder of commit aa1fc9e held its resolved config, flat, in config.yaml."""
    from pathlib import Path

    legacy = Path(__file__).resolve().parents[1] / "data" / "legacy_checkpoints" / "variants.pt"
    flat = torch.load(legacy, weights_only=False)["config"]
    assert "dgcnn_k" in flat["model"]  # the file's own, untranslated config
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(flat))
    from_yaml = load_run_config("cpu", tmp_path / "config.yaml")
    from hapose.pipelines.train import RunConfig

    assert from_yaml == RunConfig.model_validate(read_checkpoint(legacy).config)
    assert from_yaml.model.extensions.decoder_difference.scale == 5.0 and from_yaml.model.extensions.mean_pool is False


def test_weight_decay_groups_by_parameter_type():
    from torch import nn

    from hapose.model import HAPoseNet
    from hapose.pipelines.train.optim import decay_groups

    for preset in ("cpu", "paper"):
        net = HAPoseNet(load_run_config(preset).model)
        decay, no_decay = decay_groups(net)
        assert len(decay) + len(no_decay) == len(list(net.parameters()))
        ids = {id(p) for p in decay}
        # the weight matrices and kernels of linear maps, convolutions and attention projections
        for m in net.modules():
            for name, p in m.named_parameters(recurse=False):
                weighted = isinstance(m, (nn.Linear, nn.Conv1d, nn.MultiheadAttention)) and not name.endswith("bias")
                assert (id(p) in ids) == weighted, (type(m).__name__, name)
        assert id(net.scan_position.weight) not in ids and id(net.out_norm.weight) not in ids
        # the same split as "every parameter of two or more dimensions but the embedding"
        assert ids == {id(p) for n, p in net.named_parameters() if p.ndim >= 2 and not n.startswith("scan_position")}


@pytest.mark.kitti
def test_run_folder_metrics_checkpoints_and_exact_resume(sample_store, tmp_path):
    cfg = tiny()
    full = tmp_path / "full"
    report = run_train(sample_store, full, cfg, progress=False)
    assert report.steps == 4
    resolved = yaml.safe_load((full / "config.yaml").read_text())
    assert resolved == cfg.model_dump(mode="json")
    events = [json.loads(line) for line in (full / "metrics.jsonl").read_text().splitlines()]
    assert [e["step"] for e in events if e["event"] == "train"] == [1, 2, 3, 4]
    vals = [e for e in events if e["event"] == "val"]
    assert [v["step"] for v in vals] == [2, 4] and vals[0]["windows"] == 2
    assert {"ape_t", "ape_r", "identity_ape_t", "identity_ape_r", "mean_motion_ape_t", "mean_motion_ape_r"} <= set(
        vals[0]
    )
    assert sorted(p.name for p in (full / "checkpoints").iterdir()) == ["last.pt", "step_0000002.pt", "step_0000004.pt"]

    # An interrupted run: only the step-2 checkpoint made it. Resuming must land on the same weights,
    # also from a checkpoint written before an option with a default existed (model.sample_range).
    cut = tmp_path / "cut"
    (cut / "checkpoints").mkdir(parents=True)
    old = torch.load(full / "checkpoints" / "step_0000002.pt", weights_only=False)
    del old["config"]["model"]["sampling"]["max_range"]
    torch.save(old, cut / "checkpoints" / "last.pt")
    run_train(sample_store, cut, cfg, resume=True, progress=False)
    a = read_checkpoint(full / "checkpoints" / "last.pt")
    b = read_checkpoint(cut / "checkpoints" / "last.pt")
    assert a.step == b.step == 4
    for k in a.state["model"]:
        assert torch.equal(a.state["model"][k], b.state["model"][k]), k

    with pytest.raises(HaposeError) as exc:
        run_train(sample_store, full, cfg, progress=False)
    assert str(exc.value) == f"{full} already holds a run; pass --resume to continue it or choose a new RUN_DIR"
    with pytest.raises(HaposeError) as exc:
        run_train(sample_store, full, tiny(lr=0.5), resume=True, progress=False)
    assert str(exc.value) == (
        f"{full / 'checkpoints' / 'last.pt'} was trained with another config (train.lr is 0.001 in the checkpoint, "
        "0.5 now); resume with the run's own config.yaml or start a new RUN_DIR"
    )
    with pytest.raises(HaposeError) as exc:
        run_train(sample_store, tmp_path / "new", cfg, resume=True, progress=False)
    assert str(exc.value) == f"{tmp_path / 'new'} has no checkpoints/last.pt to resume from; start it without --resume"


@pytest.mark.kitti
def test_weight_average_is_the_ema_of_the_steps_resumes_and_is_what_predict_loads(sample_store, tmp_path):
    d = 0.9
    cfg = tiny(ema_decay=d, checkpoint_every=1)
    run = tmp_path / "ema"
    run_train(sample_store, run, cfg, progress=False)
    steps = [read_checkpoint(run / "checkpoints" / f"step_{s:07d}.pt") for s in (1, 2, 3, 4)]
    w = [c.state["model"] for c in steps]
    final = steps[-1].state
    # The first update copies the weights; update n + 1 blends in 1 - d_n of the new ones, with
    # d_n = min(d, (1 + n) / (3 + n)), here below the cap d = 0.9 for the first three updates.
    d1, d2, d3 = 2 / 4, 3 / 5, 4 / 6
    assert [ema_decay_at(n, d) for n in (1, 2, 3, 100)] == [d1, d2, d3, d]
    for k in w[0]:
        expect = ((w[0][k] * d1 + w[1][k] * (1 - d1)) * d2 + w[2][k] * (1 - d2)) * d3 + w[3][k] * (1 - d3)
        torch.testing.assert_close(final["ema"]["module." + k], expect, rtol=1e-5, atol=1e-6)
    assert any(not torch.equal(final["ema"]["module." + k], w[3][k]) for k in w[3])
    loaded = steps[-1].load_model()
    for k, v in loaded.state_dict().items():
        assert torch.equal(v, final["ema"]["module." + k]), k

    cut = tmp_path / "cut"
    (cut / "checkpoints").mkdir(parents=True)
    shutil.copy(run / "checkpoints" / "step_0000002.pt", cut / "checkpoints" / "last.pt")
    run_train(sample_store, cut, cfg, resume=True, progress=False)
    again = read_checkpoint(cut / "checkpoints" / "last.pt").state
    for k in final["ema"]:
        assert torch.equal(final["ema"][k], again["ema"][k]), k


@pytest.mark.kitti
def test_bad_inputs(sample_store, tmp_path):
    with pytest.raises(StoreError) as exc:
        run_train(sample_store, tmp_path / "r", tiny(val_sequences=["09"]), progress=False)
    assert str(exc.value) == f"validation sequence 09 is not in {sample_store}; it holds: 00, 03, 05, 07"
    big = load_run_config(
        "cpu", overrides={"model": {**TINY_MODEL, "window": 12}, "train": {"steps": 1, "num_workers": 0}}
    )
    with pytest.raises(StoreError) as exc:
        run_train(sample_store, tmp_path / "r", big, progress=False)
    assert str(exc.value) == (
        f"no training sequence of {sample_store} has 12 consecutive valid scans for a window of 12 "
        "(longest: 00 with 11 scans)"
    )
    with pytest.raises(StoreError) as exc:
        run_train(sample_store, tmp_path / "r", tiny(val_sequences=["00", "03", "05", "07"]), progress=False)
    assert str(exc.value) == f"every sequence of {sample_store} is held out for validation; nothing is left to train on"
    with pytest.raises(HaposeError) as exc:
        run_train(
            sample_store, tmp_path / "r", tiny(device="cuda"), progress=False
        ) if not torch.cuda.is_available() else None
    assert str(exc.value) == "--device cuda asked but torch sees no CUDA device; use --device cpu"


@pytest.mark.kitti
def test_a_run_from_before_the_config_sections_resumes(kitti_sample, dask_client, tmp_path):
    """A run folder whose last.pt the trainer of commit aa1fc9e wrote (flat model config), on the
    same store (the sample through the fast preset, in store schema 1 as then): resuming with its
    config, now in sections, is accepted; it had finished its 3 steps, so nothing is left to do and
    its weights stay as they were."""
    from pathlib import Path

    from hapose.pipelines.preprocess import run_preprocess
    from hapose.pipelines.train import RunConfig
    from hapose.preprocess import load_preprocess_config
    from hapose.store import StoreWriter

    sample_store = tmp_path / "schema1.zarr"
    fast = load_preprocess_config("fast")  # as it was then: before it kept the ground
    fast = fast.model_copy(update={"ground": fast.ground.model_copy(update={"keep_points": 0})})
    with StoreWriter(sample_store, fast, schema_version=1):
        pass  # a schema-1 store stays schema 1 when preprocessing goes on in it
    run_preprocess(kitti_sample, sample_store, config=fast, client=dask_client, progress=False)

    import torch

    from hapose.store import PoseStore

    legacy = Path(__file__).resolve().parents[1] / "data" / "legacy_checkpoints" / "cpu_like.pt"
    run = tmp_path / "old"
    (run / "checkpoints").mkdir(parents=True)
    # The old file as it is (format 1, flat model config), but for the fingerprint of its store:
    # the same preprocessing gives other bytes with other versions of Open3D and numpy, and the
    # store's identity is not what this test is about.
    raw = torch.load(legacy, map_location="cpu", weights_only=False)
    assert raw.get("format_version", 1) == 1 and "encoder" not in raw["config"]["model"]
    raw["store_fingerprint"] = PoseStore(sample_store).fingerprint
    torch.save(raw, run / "checkpoints" / "last.pt")
    legacy = tmp_path / "as_written.pt"
    shutil.copy(run / "checkpoints" / "last.pt", legacy)
    ckpt = read_checkpoint(legacy)
    report = run_train(sample_store, run, RunConfig.model_validate(ckpt.config), resume=True, progress=False)
    assert report.steps == 3
    assert (
        yaml.safe_load((run / "config.yaml").read_text())["model"]["extensions"]["cross_scan"]["reference_points"]
        == 256
    )
    assert filecmp.cmp(legacy, run / "checkpoints" / "last.pt", shallow=False)


def test_empty_store(tmp_path):
    from hapose.preprocess import PreprocessConfig
    from hapose.store import StoreWriter

    StoreWriter(tmp_path / "empty.zarr", PreprocessConfig())
    with pytest.raises(StoreError) as exc:
        run_train(tmp_path / "empty.zarr", tmp_path / "r", tiny(), progress=False)
    assert str(exc.value) == f"{tmp_path / 'empty.zarr'} holds no complete sequence; run 'hapose preprocess' first"


@pytest.mark.kitti
@pytest.mark.slow
def test_overfits_one_real_window(sample_store, tmp_path):
    """One real window (seq 07, frames 0-9: 1.1 m forward, 6.3 deg of turn): 150 steps of the cpu
    preset (about a minute on 2 idle cores; benchmarks/train.py times steps) bring the window APE
    under 5 cm and 0.01 rad."""
    cfg = load_run_config(
        "cpu",
        overrides={
            "train": {
                "steps": 150,
                "batch_size": 2,
                "lr": 1e-3,
                "warmup_steps": 20,
                "num_workers": 0,
                "log_every": 50,
                "val_every": 150,
                "checkpoint_every": 150,
                "val_sequences": ["07"],
                "train_sequences": ["07"],
                "val_windows": 1,
                "augment": {"strides": [1], "rotate_z": False, "yaw_rate": 0.0, "speed": 0.0},
            }
        },
    )
    report = run_train(sample_store, tmp_path / "overfit", cfg, progress=False)
    v = report.last_validation.to_dict()
    assert v["windows"] == 1
    assert v["identity_ape_t"] > 0.5 and v["identity_ape_r"] > 0.05  # the window really moves
    assert v["ape_t"] < 0.05 and v["ape_r"] < 0.01, v


def test_validation_splits_turning_from_straight_windows():
    """An identity "model" over one straight and one turning window (0.02 rad a scan): the turn's
    rotation error is the RMSE of 0.02 k over k = 0..9, the straight window's is zero."""
    from hapose.model import SampledScans
    from hapose.pipelines.train import validate_windows

    class Still(torch.nn.Module):
        def forward(self, points, reference=None):
            return torch.eye(4).expand(points.shape[0], points.shape[1], 4, 4).clone()

    z = np.array([0.0, 0.0, 1.0])
    straight = np.stack([make_se3(np.eye(3), [0.5 * k, 0, 0]) for k in range(10)])
    turn = np.stack([make_se3(rotation_about_axis(z, 0.02 * k), [0.5 * k, 0, 0]) for k in range(10)])
    items = [
        {
            "scans": SampledScans(np.zeros((10, 8, 6), np.float32)),
            "poses": P.astype(np.float32),
            "sequence": "x",
            "start": 0,
            "stride": 1,
        }
        for P in (straight, turn)
    ]
    seen = []
    res = validate_windows(
        Still(),
        items,
        "cpu",
        guesses={"identity": np.broadcast_to(np.eye(4), (10, 4, 4))},
        on_window=lambda p, g: seen.append((p, g)),
    ).to_dict()
    assert len(seen) == 2 and all(np.array_equal(p, np.tile(np.eye(4), (10, 1, 1))) for p, _ in seen)
    np.testing.assert_allclose(seen[1][1], turn, atol=1e-6)
    rms_turn = 0.02 * np.sqrt(np.mean(np.arange(10) ** 2))
    rms_t = 0.5 * np.sqrt(np.mean(np.arange(10) ** 2))
    assert res["windows"] == 2 and res["turning"]["windows"] == 1 and res["straight"]["windows"] == 1
    assert res["turning"]["ape_r"] == pytest.approx(rms_turn, abs=1e-6)
    assert res["straight"]["ape_r"] == pytest.approx(0.0, abs=1e-6)
    assert res["ape_r"] == pytest.approx(rms_turn / 2, abs=1e-6)
    assert res["turning"]["ape_t"] == pytest.approx(rms_t, abs=1e-5) and res["straight"][
        "identity_ape_t"
    ] == pytest.approx(rms_t, abs=1e-5)
    assert res["turning"]["identity_ape_r"] == res["turning"]["ape_r"]


def test_validation_windows_skip_missing_scans():
    from types import SimpleNamespace

    from hapose.pipelines.train.validation import validation_windows

    ok = np.ones(40, bool)
    ok[12] = False
    store = SimpleNamespace(sequence=lambda name: SimpleNamespace(array=lambda key: ok))
    starts = [s.start for s in validation_windows(store, ["07"], 10, 4)]
    assert starts == [0, 20, 30]  # evenly spread 0, 10, 20, 30; the window at 10 holds scan 12


@pytest.mark.kitti
def test_resume_may_change_the_length_and_the_device_and_nothing_else(sample_store, tmp_path, umask_027):
    import stat

    from hapose.store import PoseStore

    run = tmp_path / "run"
    run_train(sample_store, run, tiny(), progress=False)  # 4 steps, device auto
    last = run / "checkpoints" / "last.pt"
    for path in (run / "config.yaml", run / "metrics.jsonl", last, run / "checkpoints" / "step_0000002.pt"):
        assert stat.S_IMODE(path.stat().st_mode) == umask_027, path  # as the umask says, like any tool's files
    store = PoseStore(sample_store)
    ckpt = read_checkpoint(last)
    assert ckpt.preprocess_config == store.attrs["preprocess_config"] and ckpt.channels == store.channels

    # A longer schedule on another device value: steps 5 and 6 follow the cosine of 6 steps.
    longer = tiny(steps=6, device="cpu")
    report = run_train(sample_store, run, longer, resume=True, progress=False)
    assert report.steps == 6
    events = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    train = [e for e in events if e["event"] == "train"]
    assert [e["step"] for e in train] == [1, 2, 3, 4, 5, 6]
    assert [e["step"] for e in events if e["event"] == "val"] == [2, 4, 6]
    for e in train[4:]:
        assert e["lr"] == pytest.approx(1e-3 * lr_factor(e["step"], longer.train), rel=1e-12)
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == [
        "last.pt", "step_0000002.pt", "step_0000004.pt", "step_0000006.pt"]
    assert read_checkpoint(last).step == 6 and read_checkpoint(last).config["train"]["steps"] == 6
    assert yaml.safe_load((run / "config.yaml").read_text())["train"]["steps"] == 6

    # Back to auto, 2 steps more.
    assert run_train(sample_store, run, tiny(steps=8, device="auto"), resume=True, progress=False).steps == 8

    # A length that ends before the checkpoint, and any other change, are refused.
    with pytest.raises(HaposeError) as exc:
        run_train(sample_store, run, tiny(steps=7), resume=True, progress=False)
    assert str(exc.value) == f"{last} is at step 8, past train.steps 7; resume with --steps 8 or more"
    with pytest.raises(HaposeError) as exc:
        run_train(sample_store, run, tiny(steps=10, lr=0.5), resume=True, progress=False)
    assert str(exc.value) == (
        f"{last} was trained with another config (train.lr is 0.001 in the checkpoint, 0.5 now); resume with "
        "the run's own config.yaml or start a new RUN_DIR"
    )
    assert read_checkpoint(last).step == 8


def test_a_resumed_schedule_of_another_length_sets_the_rate_of_the_current_step():
    from hapose.pipelines.train.optim import build_optimizer, restart_schedule

    net = torch.nn.Linear(3, 3)
    short = TrainConfig(steps=4, warmup_steps=1, lr=1e-3)
    opt, sched = build_optimizer(net, short)
    for _ in range(4):
        opt.step()
        sched.step()
    state = {"optimizer": opt.state_dict(), "scheduler": sched.state_dict()}
    assert opt.param_groups[0]["lr"] == pytest.approx(1e-3 * short.min_lr_ratio)  # the end of 4 steps

    for steps in (4, 10):
        cfg = TrainConfig(steps=steps, warmup_steps=1, lr=1e-3)
        opt, sched = build_optimizer(net, cfg)
        opt.load_state_dict(state["optimizer"])
        sched.load_state_dict(state["scheduler"])
        restart_schedule(opt, sched)
        want = 1e-3 * lr_factor(4, cfg)
        assert [g["lr"] for g in opt.param_groups] == [want, want] and sched.get_last_lr() == [want, want]
    assert want > 5 * 1e-3 * short.min_lr_ratio  # 4 of 10 steps: well above the floor


def _batch(points: torch.Tensor) -> dict:
    from hapose.model import SampledScans

    return {"scans": SampledScans(points), "poses": torch.eye(4).expand(len(points), 4, 4, 4).clone(),
            "sequence": ["07", "00"], "start": [2, 5], "stride": [1, 1]}


def test_a_non_finite_loss_names_non_finite_points_before_blaming_the_learning_rate():
    from hapose.model import HAPoseNet, ModelConfig
    from hapose.pipelines.train.optim import build_optimizer
    from hapose.pipelines.train.trainer import Trainer

    cfg = tiny()
    torch.manual_seed(0)
    net = HAPoseNet(ModelConfig.model_validate(TINY_MODEL))
    opt, sched = build_optimizer(net, cfg.train)
    trainer = Trainer(net, opt, sched, [], loss=cfg.train.loss, device="cpu", amp=False, grad_clip=1.0,
                      source="/data/store.zarr")
    points = torch.randn(2, 4, 32, 6)
    trainer.run_step(_batch(points))  # finite data: a step
    points[1, 2, 7, 0] = float("nan")
    with pytest.raises(HaposeError) as exc:
        trainer.run_step(_batch(points))
    assert str(exc.value) == (
        "training step 1: the loss is nan because the points are not finite (NaN or inf) in the window of "
        "sequence 00 from scan 5 of /data/store.zarr; check the store with 'hapose inspect --verify "
        "/data/store.zarr' and rebuild those sequences with 'hapose preprocess --overwrite --sequences ...'"
    )
    # Finite data and weights gone to NaN: the run diverged.
    with torch.no_grad():
        next(net.parameters()).fill_(float("nan"))
    with pytest.raises(HaposeError) as exc:
        trainer.run_step(_batch(torch.randn(2, 4, 32, 6)))
    assert str(exc.value) == "training diverged at step 1 (loss nan); lower train.lr or raise warmup_steps"
