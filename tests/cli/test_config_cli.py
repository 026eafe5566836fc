"""``hapose config show|list``, the preset lists of each command, ``hapose train --set`` and
``--tensorboard``'s bad input, through CliRunner: output, exit codes, exact lines."""

from __future__ import annotations

import sys

import pytest
import yaml
from drives import tiny_run_yaml, write_tiny_store
from typer.testing import CliRunner

from hapose.cli.app import app
from hapose.config import PRESET_DIR
from hapose.pipelines.train import load_run_config
from hapose.preprocess import load_preprocess_config

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


def test_config_list_names_each_preset_with_its_command():
    r = invoke("config", "list")
    assert r.exit_code == 0, r.output
    assert r.stdout == (
        "cpu        training                 hapose train --preset cpu\n"
        "cpu-paper  training                 hapose train --preset cpu-paper\n"
        "fast       preprocessing            hapose preprocess --config fast\n"
        "paper      preprocessing, training  hapose preprocess --config paper; hapose train --preset paper\n"
        "sim        preprocessing            hapose preprocess --config sim\n"
    )


@pytest.mark.parametrize("preset", ["fast", "sim"])
def test_config_show_of_a_preprocessing_preset_is_every_key_and_reads_back_the_same(preset, tmp_path):
    r = invoke("config", "show", preset)
    assert r.exit_code == 0, r.output
    assert r.stdout.splitlines()[0] == f"# {preset}, every key resolved; read by 'hapose preprocess --config {preset}'"
    shown = yaml.safe_load(r.stdout)
    assert list(shown) == ["preprocess"]
    cfg = load_preprocess_config(preset)
    # every key, also those the preset leaves at their defaults and those a dump leaves out (min_points)
    assert shown["preprocess"]["ground"]["ransac_n"] == 3 and shown["preprocess"]["correction"]["angle_deg"] == 0.205
    assert shown["preprocess"]["padding"] == {"max_points": 8192, "min_points": 256, "seed": 0}
    assert "min_points" not in cfg.model_dump()["padding"]
    (tmp_path / "shown.yaml").write_text(r.stdout)
    assert load_preprocess_config(str(tmp_path / "shown.yaml")) == cfg


@pytest.mark.parametrize("preset", ["cpu", "cpu-paper"])
def test_config_show_of_a_training_preset_reads_back_the_same(preset, tmp_path):
    r = invoke("config", "show", preset)
    assert r.exit_code == 0, r.output
    assert r.stdout.splitlines()[0] == f"# {preset}, every key resolved; read by 'hapose train --preset {preset}'"
    shown = yaml.safe_load(r.stdout)
    assert list(shown) == ["model", "train"]
    cfg = load_run_config(preset)
    assert shown == cfg.model_dump(mode="json")
    assert "  normal_lift: [16, 32]\n" in r.stdout  # lists of numbers on one line, as the presets write them
    (tmp_path / "shown.yaml").write_text(r.stdout)
    assert load_run_config(str(tmp_path / "shown.yaml")) == cfg


def test_config_show_of_paper_has_both_kinds_and_a_file_is_shown_as_its_command_reads_it(tmp_path):
    r = invoke("config", "show", "paper")
    assert r.exit_code == 0, r.output
    assert r.stdout.splitlines()[0] == (
        "# paper, every key resolved; read by 'hapose preprocess --config paper' and 'hapose train --preset paper'"
    )
    assert list(yaml.safe_load(r.stdout)) == ["preprocess", "model", "train"]
    mine = tmp_path / "mine.yaml"
    mine.write_text("preprocess:\n  voxel:\n    size: 0.2\n")
    r = invoke("config", "show", mine)
    assert r.exit_code == 0, r.output
    assert r.stdout.splitlines()[0] == f"# {mine}, every key resolved; read by 'hapose preprocess --config {mine}'"
    shown = yaml.safe_load(r.stdout)["preprocess"]
    assert shown["voxel"] == {"size": 0.2} and shown["padding"]["max_points"] == 80_000  # the model's defaults


def test_config_show_bad_input_is_one_line(tmp_path):
    r = invoke("config", "show", "nope")
    assert r.exit_code == 2
    assert r.stderr == "error: nope is neither a YAML file nor a preset; presets: cpu, cpu-paper, fast, paper, sim\n"
    bad = tmp_path / "bad.yaml"
    bad.write_text("model:\n  window: 1\ntrain: {}\n")
    r = invoke("config", "show", bad)
    assert r.exit_code == 2
    assert r.stderr == f"error: {bad}: model.window: Input should be greater than or equal to 2\n"


def test_train_lists_only_training_presets_and_says_where_a_preprocessing_one_goes(tmp_path):
    r = invoke("train", tmp_path / "s.zarr", tmp_path / "run", "--preset", "nope")
    assert r.exit_code == 2
    assert r.stderr == (
        "error: nope is neither a YAML file nor a training preset; training presets: cpu, cpu-paper, paper\n"
    )
    r = invoke("train", tmp_path / "s.zarr", tmp_path / "run", "--preset", "sim")
    assert r.exit_code == 2
    assert r.stderr == (
        "error: sim is a preprocessing preset ('hapose preprocess --config sim'), not a training one; "
        "training presets: cpu, cpu-paper, paper\n"
    )
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(
    ("options", "line"),
    [
        (["train.lrr=0.1"], "--set train.lrr=0.1: unknown key train.lrr; train has: steps, batch_size, lr, "
         "weight_decay, warmup_steps, min_lr_ratio, grad_clip, ema_decay, amp, seed, num_workers, log_every, "
         "val_every, checkpoint_every, val_sequences, train_sequences, val_windows, augment, loss, device"),
        (["modle.window=4"], "--set modle.window=4: unknown key modle; the config has: model, train"),
        (["model.num_heads=4"], "--set model.num_heads=4: unknown key model.num_heads; model has: window, sampling, "
         "encoder, attention, decoder, extensions"),
        (["model.dgcnn_k=8"], "--set model.dgcnn_k=8: model.dgcnn_k is now model.encoder.k (the model config has "
         "sections; see docs/training.md)"),
        (["train.lr=fast"], "--set train.lr=fast: train.lr: Input should be a valid number, unable to parse string "
         "as a number"),
        (["train.steps=10", "train.lr=-1"], "--set train.lr=-1: train.lr: Input should be greater than 0"),
        (["model.attention.point_heads=3"], "--set model.attention.point_heads=3: model: Value error, "
         "encoder.embed_dim 128 is not divisible by attention.point_heads 3"),
        (["train.augment.strides=[1, -1]"], "--set train.augment.strides=[1, -1]: train.augment.strides.1: Input "
         "should be greater than or equal to 0"),
        (["train.lr.max=1"], "--set train.lr.max=1: train.lr is a value, not a section of keys"),
        (["train.lr"], "--set train.lr: expected KEY=VALUE with a dotted key, e.g. --set train.lr=3e-4"),
        (["train.lr=[1"], "--set train.lr=[1: '[1' is not a YAML value"),
    ],
)
def test_train_set_bad_key_or_value_is_one_line_naming_it(options, line, tmp_path):
    args = [a for o in options for a in ("--set", o)]
    r = invoke("train", tmp_path / "s.zarr", tmp_path / "run", *args)
    assert r.exit_code == 2
    assert r.stderr == f"error: {line}\n"
    assert not (tmp_path / "run").exists()


def test_set_values_are_yaml_with_text_fields_kept_as_text():
    cfg = load_run_config("cpu", set_options=[
        "train.lr=3e-4", "train.val_sequences=[07, 09]", "train.train_sequences=[00,03]", "train.amp=false",
        "model.decoder.hidden=[64, 32]", "model.extensions.cross_scan=null", "model.sampling.max_range=40",
    ])
    assert cfg.train.lr == 3e-4 and cfg.train.amp is False
    assert cfg.train.val_sequences == ("07", "09") and cfg.train.train_sequences == ("00", "03")  # not 7 and 9
    assert cfg.model.decoder.hidden == (64, 32) and cfg.model.extensions.cross_scan is None
    assert cfg.model.sampling.max_range == 40.0
    # a later --set of a key wins; a section turned off and on again takes its defaults and the key
    cfg = load_run_config("cpu", set_options=["train.lr=0.1", "train.lr=0.2", "model.extensions.cross_scan=null",
                                              "model.extensions.cross_scan.k=2"])
    assert cfg.train.lr == 0.2 and cfg.model.extensions.cross_scan.k == 2
    assert cfg.model.extensions.cross_scan.reference_points == 0  # the section's default, not the preset's 1024
    # --set lies over --config, and the named options (here as load_run_config's overrides) over --set
    cfg = load_run_config("cpu", overrides={"train": {"steps": 7}}, set_options=["train.steps=9", "train.seed=3"])
    assert (cfg.train.steps, cfg.train.seed) == (7, 3)


def test_an_error_of_the_files_is_not_blamed_on_a_set_option(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("train:\n  batch_size: 0\n")
    from hapose.errors import ConfigError

    with pytest.raises(ConfigError) as exc:
        load_run_config("cpu", bad, set_options=["train.lr=0.1"])
    assert str(exc.value) == (
        f"{PRESET_DIR / 'cpu.yaml'} + {bad}: train.batch_size: Input should be greater than or equal to 1"
    )


def test_train_with_set_and_tensorboard_records_both_and_a_resume_without_the_set_is_refused(tmp_path):
    pytest.importorskip("tensorboard")
    store = write_tiny_store(tmp_path / "s.zarr")
    tiny = tmp_path / "tiny.yaml"
    tiny.write_text(tiny_run_yaml(batch_size=2, num_workers=0, log_every=1, val_windows=2))
    run = tmp_path / "run"
    args = ["train", store, run, "--config", tiny, "--steps", 2, "--quiet"]
    r = invoke(*args, "--set", "train.lr=2e-3", "--set", "train.val_sequences=[01]", "--tensorboard")
    assert r.exit_code == 0, r.output
    assert r.stdout.startswith("trained 2 steps in ") and "validation window APE: " in r.stdout
    text = (run / "config.yaml").read_text()
    assert text.splitlines()[1:3] == ["#   --set train.lr=2e-3", "#   --set train.val_sequences=[01]"]
    resolved = yaml.safe_load(text)["train"]
    assert (resolved["lr"], resolved["val_sequences"], resolved["steps"]) == (0.002, ["01"], 2)
    assert len(list((run / "tensorboard").glob("events.out.tfevents.*"))) == 1
    r = invoke(*args, "--resume", "--set", "train.val_sequences=[01]")
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: {run / 'checkpoints' / 'last.pt'} was trained with another config (train.lr is 0.002 in the "
        "checkpoint, 0.001 now; the checkpoint's run had --set train.lr=2e-3 --set train.val_sequences=[01], this "
        "one --set train.val_sequences=[01]); resume with the same --set options or the run's own config.yaml, or "
        "start a new RUN_DIR\n"
    )


def test_train_tensorboard_without_the_package_is_one_line(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "tensorboard", None)
    r = invoke("train", tmp_path / "s.zarr", tmp_path / "run", "--tensorboard")
    assert r.exit_code == 2
    assert r.stderr == (
        "error: --tensorboard needs the tensorboard package, which is not installed: "
        "pip install 'hapose[tensorboard]'\n"
    )
    assert not (tmp_path / "run").exists()
