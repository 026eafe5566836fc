"""``--tensorboard`` mirrors metrics.jsonl as TensorBoard events; ``--set`` options are kept in the
run folder and named when a resume changes the config. On a tiny synthetic store (no KITTI)."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest
import yaml
from drives import write_tiny_store

from hapose.config import flatten
from hapose.errors import HaposeError, MissingDependencyError
from hapose.pipelines.train import load_run_config, run_train

#: A network of 16-wide attention over 32 points a scan, without the cpu preset's extensions.
TINY_MODEL = {"window": 4, "sampling": {"num_points": 32},
              "encoder": {"k": 6, "normal_lift": [8, 8], "channels": [16], "embed_dim": 16},
              "attention": {"point_layers": 1, "point_ff": 32, "scan_layers": 1, "scan_ff": 32},
              "decoder": {"hidden": [16, 16]},
              "extensions": {"cross_scan": None, "mean_pool": False, "decoder_steps": "absolute"}}
TRAIN = {"steps": 3, "batch_size": 2, "num_workers": 0, "log_every": 1, "val_every": 2, "checkpoint_every": 2,
         "val_sequences": ["01"], "val_windows": 2, "warmup_steps": 1}


@pytest.fixture(scope="module")
def tiny_store(tmp_path_factory):
    return write_tiny_store(tmp_path_factory.mktemp("tiny") / "store.zarr")


def scalars(directory) -> dict[str, list[tuple[int, float]]]:
    """Every scalar of a TensorBoard log folder: tag -> [(step, value)] in step order."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(directory), size_guidance={"scalars": 0})
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def test_tensorboard_events_are_the_metrics_of_metrics_jsonl(tiny_store, tmp_path):
    pytest.importorskip("tensorboard")
    run = tmp_path / "run"
    set_options = ["train.lr=2e-3", "model.attention.point_heads=2"]
    cfg = load_run_config("cpu", overrides={"model": TINY_MODEL, "train": TRAIN}, set_options=set_options)
    run_train(tiny_store, run, cfg, progress=False, set_options=set_options, tensorboard=True)

    events = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert [(e["event"], e["step"]) for e in events] == [("train", 1), ("train", 2), ("val", 2), ("train", 3),
                                                         ("val", 3)]
    expected: dict[str, list[tuple[int, float]]] = {}
    for e in events:
        for key, value in flatten(e).items():
            if key not in ("event", "step") and value is not None:  # None: a split without windows
                expected.setdefault(f"{e['event']}/{key.replace('.', '/')}", []).append((e["step"], value))
    logged = scalars(run / "tensorboard")
    assert sorted(logged) == sorted(expected)
    assert {"train/loss", "train/lr", "val/ape_t", "val/straight/ape_t", "val/mean_motion_ape_r"} <= set(logged)
    # the drive goes straight: no turning window, whose errors metrics.jsonl gives as null
    assert logged["val/turning/windows"] == [(2, 0.0), (3, 0.0)] and "val/turning/ape_t" not in logged
    assert events[-1]["turning"]["ape_t"] is None
    for tag, values in expected.items():
        assert [s for s, _ in logged[tag]] == [s for s, _ in values], tag
        np.testing.assert_allclose([v for _, v in logged[tag]], [v for _, v in values], rtol=1e-6, err_msg=tag)
    assert logged["train/lr"][0][1] == pytest.approx(2e-3, rel=1e-6)  # the --set lr (warm-up of 1 step is over)
    assert cfg.model.attention.point_heads == 2

    # The --set options: in config.yaml's header (the YAML below it unchanged) and in the checkpoints.
    text = (run / "config.yaml").read_text()
    assert text.startswith(
        "# resolved from the preset, --config and these --set options (give them again with --resume):\n"
        "#   --set train.lr=2e-3\n#   --set model.attention.point_heads=2\n"
    )
    assert yaml.safe_load(text) == cfg.model_dump(mode="json")
    from hapose.model import read_checkpoint

    assert read_checkpoint(run / "checkpoints" / "last.pt").set_options == set_options


def test_a_resume_with_other_set_options_is_refused_naming_them(tiny_store, tmp_path):
    run = tmp_path / "run"
    train = {k: v for k, v in TRAIN.items() if k != "steps"}
    base = {"model": TINY_MODEL, "train": {**train, "val_sequences": []}}
    started = ["train.lr=2e-3", "train.steps=3"]
    run_train(tiny_store, run, load_run_config("cpu", overrides=base, set_options=started), progress=False,
              set_options=started)
    last = run / "checkpoints" / "last.pt"
    for now, flags in ((["train.steps=3"], "--set train.steps=3"), (["train.steps=3", "train.lr=0.5"],
                                                                    "--set train.steps=3 --set train.lr=0.5")):
        with pytest.raises(HaposeError) as exc:
            run_train(tiny_store, run, load_run_config("cpu", overrides=base, set_options=now), resume=True,
                      progress=False, set_options=now)
        lr = 0.001 if len(now) == 1 else 0.5
        assert str(exc.value) == (
            f"{last} was trained with another config (train.lr is 0.002 in the checkpoint, {lr} now; the "
            f"checkpoint's run had --set train.lr=2e-3 --set train.steps=3, this one {flags}); resume with the same "
            "--set options or the run's own config.yaml, or start a new RUN_DIR"
        )
    # the same --set but a longer run, or the same values another way (the run's config.yaml), resume
    longer = ["train.lr=2e-3", "train.steps=4"]
    report = run_train(tiny_store, run, load_run_config("cpu", overrides=base, set_options=longer), resume=True,
                       progress=False, set_options=longer)
    assert report.steps == 4
    again = load_run_config("cpu", run / "config.yaml", overrides={"train": {"steps": 5}})
    assert run_train(tiny_store, run, again, resume=True, progress=False).steps == 5
    assert "--set" not in (run / "config.yaml").read_text()


def test_tensorboard_without_the_package_is_one_line_before_anything_is_read(tiny_store, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "tensorboard", None)  # import tensorboard raises ImportError
    cfg = load_run_config("cpu", overrides={"model": TINY_MODEL, "train": TRAIN})
    with pytest.raises(MissingDependencyError) as exc:
        run_train(tmp_path / "no-store.zarr", tmp_path / "run", cfg, progress=False, tensorboard=True)
    assert str(exc.value) == (
        "--tensorboard needs the tensorboard package, which is not installed: pip install 'hapose[tensorboard]'"
    )
    assert not (tmp_path / "run").exists()
