"""``hapose train`` and ``hapose predict`` through CliRunner: outputs, exit codes, exact lines."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from drives import tiny_run_yaml
from typer.testing import CliRunner

from hapose.cli.app import app

runner = CliRunner()
pytestmark = pytest.mark.kitti

TINY = tiny_run_yaml(batch_size=2, num_workers=0, val_windows=2, log_every=1)


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


@pytest.fixture
def tiny_yaml(tmp_path):
    p = tmp_path / "tiny.yaml"
    p.write_text(TINY)
    return p


def test_train_then_predict(sample_store, tiny_yaml, tmp_path):
    run = tmp_path / "run"
    r = invoke("train", sample_store, run, "--config", tiny_yaml, "--steps", 3, "--val-sequences", "07", "--quiet")
    assert r.exit_code == 0, r.output
    assert r.stdout.startswith("trained 3 steps in ")
    assert "validation window APE: " in r.stdout and "over 2 windows (identity " in r.stdout
    # windows of 4 scans of seq 07 frames 0-9 (6.3 deg of turn in all): one of them turns by more
    # than the 0.05 rad that makes a window a turning one
    assert "\n  over the turning windows (1 of 2): " in r.stdout
    assert (run / "checkpoints" / "last.pt").is_file() and (run / "config.yaml").is_file()
    r = invoke("train", sample_store, run, "--config", tiny_yaml, "--steps", 3, "--val-sequences", "07", "--quiet")
    assert r.exit_code == 2
    assert r.stderr == f"error: {run} already holds a run; pass --resume to continue it or choose a new RUN_DIR\n"
    # A longer run on another device resumes (steps 4 and 5, the schedule of 5 steps); other changes do not.
    r = invoke("train", sample_store, run, "--config", tiny_yaml, "--steps", 5, "--val-sequences", "07", "--resume",
               "--device", "cpu", "--quiet")
    assert r.exit_code == 0, r.output
    assert r.stdout.startswith("trained 5 steps in ")
    steps = [json.loads(line)["step"] for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert steps == [1, 2, 3, 3, 4, 5, 5]  # train events 1-5, validations at 3 and 5
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == ["last.pt", "step_0000003.pt", "step_0000005.pt"]
    r = invoke("train", sample_store, run, "--config", tiny_yaml, "--steps", 4, "--val-sequences", "07", "--resume",
               "--quiet")
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: {run / 'checkpoints' / 'last.pt'} is at step 5, past train.steps 4; resume with --steps 5 or more\n"
    )
    faster = tmp_path / "lr.yaml"
    faster.write_text(TINY + "  lr: 0.5\n")
    r = invoke("train", sample_store, run, "--config", faster, "--steps", 5, "--val-sequences", "07", "--resume",
               "--quiet")
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: {run / 'checkpoints' / 'last.pt'} was trained with another config (train.lr is 0.001 in the "
        "checkpoint, 0.5 now); resume with the run's own config.yaml or start a new RUN_DIR\n"
    )
    out = tmp_path / "pred"
    r = invoke("predict", sample_store, out, "--checkpoint", run / "checkpoints" / "last.pt",
               "--sequences", "03,07", "--quiet")
    assert r.exit_code == 0, r.output
    assert r.stdout.splitlines()[0].startswith("sequence 03: 10 scans in 3 windows, ")
    assert (out / "03.txt").read_text().count("\n") == 10
    r = invoke("predict", sample_store, out, "--checkpoint", run / "checkpoints" / "last.pt",
               "--window", 9, "--quiet")
    assert r.exit_code == 2
    assert r.stderr == "error: --window 9: the checkpoint was trained on windows of 4; use 2 to 4\n"
    r = invoke("predict", sample_store, out, "--checkpoint", run / "checkpoints" / "last.pt",
               "--device", "tpu", "--quiet")
    assert r.exit_code == 2
    assert r.stderr == "error: --device 'tpu': expected cpu, cuda or auto\n"


def test_train_bad_input(sample_store, tiny_yaml, tmp_path):
    r = invoke("train", sample_store, tmp_path / "r", "--config", tiny_yaml, "--val-sequences", "08", "--quiet")
    assert r.exit_code == 2
    assert r.stderr == f"error: validation sequence 08 is not in {sample_store}; it holds: 00, 03, 05, 07\n"
    r = invoke("train", tmp_path / "nostore", tmp_path / "r", "--quiet")
    assert r.exit_code == 2
    assert r.stderr == f"error: {tmp_path / 'nostore'} does not exist; create a store with 'hapose preprocess'\n"
    bad = tmp_path / "bad.yaml"
    bad.write_text("model:\n  encoder:\n    embed_dim: 30\n")
    r = invoke("train", sample_store, tmp_path / "r", "--config", bad, "--quiet")
    assert r.exit_code == 2
    assert r.stderr.startswith("error: ") and (
        "model: Value error, encoder.embed_dim 30 is not divisible by attention.point_heads 4" in r.stderr
    )
    r = invoke("train", sample_store, tmp_path / "r", "--device", "tpu", "--quiet")
    assert r.exit_code == 2
    assert r.stderr == "error: --device 'tpu': expected cpu or cuda\n"


@pytest.fixture(scope="module")
def checkpoint(sample_store, tmp_path_factory):
    """A 2-step tiny checkpoint trained on the sample store."""
    from hapose.pipelines.train import load_run_config, run_train

    tmp = tmp_path_factory.mktemp("cli-run")
    (tmp / "tiny.yaml").write_text(TINY)
    run_train(sample_store, tmp / "run", load_run_config("cpu", tmp / "tiny.yaml", {"train": {"steps": 2}}),
              progress=False)
    return tmp / "run" / "checkpoints" / "last.pt"


def test_predict_bad_input(sample_store, checkpoint, tmp_path):
    out = tmp_path / "pred"
    for option, line in (
        (["-W", 0], "--window 0: the checkpoint was trained on windows of 4; use 2 to 4"),
        (["-S", 0], "--stride 0: consecutive windows must share a scan; use 1 to 3 for windows of 4"),
        (["-W", 3, "-S", 0], "--stride 0: consecutive windows must share a scan; use 1 to 2 for windows of 3"),
        (["--passes", 0], "--passes 0: use 1 to 64 network passes a window"),
        (["--passes", 65], "--passes 65: use 1 to 64 network passes a window"),
    ):
        r = invoke("predict", sample_store, out, "--checkpoint", checkpoint, *option, "--quiet")
        assert (r.exit_code, r.stderr) == (2, f"error: {line}\n"), option
    assert not out.exists()

    (tmp_path / "notes.txt").write_text("mine\n")
    r = invoke("predict", sample_store, tmp_path / "notes.txt", "--checkpoint", checkpoint, "--sequences", "07",
               "--quiet")
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: {tmp_path / 'notes.txt'} is a file; expected a folder for XX.txt and run.json: choose another "
        "OUT_DIR\n"
    )
    assert (tmp_path / "notes.txt").read_text() == "mine\n"

    from hapose.preprocess import load_preprocess_config
    from hapose.store import SequenceMeta, StoreWriter

    writer = StoreWriter(tmp_path / "s.zarr", load_preprocess_config("fast"))
    writer.plan_sequence(SequenceMeta("03", np.arange(3), np.arange(3) * 0.1, np.eye(4), None, "sha256:x"))
    r = invoke("predict", tmp_path / "s.zarr", out, "--checkpoint", checkpoint, "--quiet")
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: {tmp_path / 's.zarr'} holds no complete sequence (incomplete: 03); re-run 'hapose preprocess' with "
        "the same arguments to finish them\n"
    )
    assert not out.exists()


def test_predict_refuses_a_checkpoint_of_another_preprocessing(sample_store, checkpoint, tmp_path):
    import torch

    ckpt = torch.load(checkpoint, weights_only=False)
    ckpt["preprocess_config"]["voxel"]["size"] = 0.2
    torch.save(ckpt, tmp_path / "other.pt")
    out = tmp_path / "pred"
    r = invoke("predict", sample_store, out, "--checkpoint", tmp_path / "other.pt", "--sequences", "07", "--quiet")
    what = (
        f"{tmp_path / 'other.pt'} was trained on a store preprocessed otherwise than {sample_store} (voxel.size is "
        "0.2 in training, 0.4 here)"
    )
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: {what}; preprocess the drives into a new store with the training store's config in a --config "
        "file (no preset has it; 'hapose inspect --json' prints it), or pass --allow-config-mismatch to predict "
        "anyway\n"
    )
    assert not out.exists()
    r = invoke("predict", sample_store, out, "--checkpoint", tmp_path / "other.pt", "--sequences", "07",
               "--allow-config-mismatch", "--quiet")
    assert r.exit_code == 0, r.output
    assert r.stderr == f"WARNING hapose.pipelines.predict: {what}; predicting anyway (--allow-config-mismatch)\n"
    run = json.loads((out / "run.json").read_text())
    assert run["preprocess_check"] == "mismatch allowed"
    assert run["preprocess_mismatch"] == {"voxel.size": {"checkpoint": 0.2, "store": 0.4}}


def test_predict_format_tum(kitti_sample, sample_store, checkpoint, tmp_path):
    from hapose.trajectories import read_kitti_poses, read_tum_poses

    out = tmp_path / "pred"
    r = invoke("predict", sample_store, out, "--checkpoint", checkpoint, "--sequences", "07", "--quiet")
    assert r.exit_code == 0, r.output
    T_kitti = read_kitti_poses(out / "07.txt")
    r = invoke("predict", sample_store, out, "--checkpoint", checkpoint, "--sequences", "07", "--pose-format", "tum",
               "--quiet")
    assert r.exit_code == 0, r.output
    assert r.stdout.splitlines()[0].endswith(f" -> {out / '07.tum'}")
    # 07.txt of the first run stays (hapose deletes nothing); run.json says 07.tum is this run's, and
    # 'hapose evaluate' reads that one
    assert sorted(p.name for p in out.iterdir()) == ["07.tum", "07.txt", "run.json"]
    from hapose.trajectories.files import trajectory_files

    assert trajectory_files(out) == {"07": out / "07.tum"}
    times, T = read_tum_poses(out / "07.tum")
    from hapose.store import PoseStore

    np.testing.assert_allclose(times, PoseStore(sample_store).sequence("07").array("timestamps"), rtol=0, atol=1e-9)
    # the store keeps times.txt's seconds to the microsecond (pykitti's timedelta)
    np.testing.assert_allclose(times, np.loadtxt(kitti_sample / "sequences" / "07" / "times.txt"), rtol=0, atol=1e-6)
    # The same poses: the network's rotations are orthonormal to float32 (4e-7 here); a quaternion
    # holds the nearest rotation.
    np.testing.assert_allclose(T, T_kitti, rtol=0, atol=1e-6)
    assert json.loads((out / "run.json").read_text())["format"] == "tum"
    r = invoke("evaluate", kitti_sample, out, "--json", "-")
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["sequences"][0]["est_path"] == str(out / "07.tum")


def test_predict_bad_format(tmp_path):
    r = invoke("predict", tmp_path / "nostore", tmp_path / "pred", "--pose-format", "csv", "--quiet")
    assert (r.exit_code, r.stderr) == (2, "error: --pose-format 'csv': expected kitti or tum\n")
    # the old name still works, with one line saying so
    r = invoke("predict", tmp_path / "nostore", tmp_path / "pred", "--format", "csv", "--quiet")
    assert (r.exit_code, r.stderr) == (2, "warning: --format is deprecated for the pose format; use --pose-format\n"
                                          "error: --pose-format 'csv': expected kitti or tum\n")
    r = invoke("predict", tmp_path / "nostore", tmp_path / "pred", "--format", "tum", "--pose-format", "kitti")
    assert (r.exit_code, r.stderr.splitlines()[-1]) == (
        2, "error: --format tum and --pose-format kitti both name the pose format; give --pose-format only")
    assert not (tmp_path / "pred").exists()


@pytest.mark.kitti
def test_predict_never_runs_a_checkpoints_code_and_refuses_a_damaged_one(sample_store, checkpoint, tmp_path):
    import torch

    target = tmp_path / "created-by-the-checkpoint"

    class Payload:
        def __reduce__(self):
            return (Path.touch, (target,))

    ckpt = torch.load(checkpoint, weights_only=False)
    torch.save({**ckpt, "step": Payload()}, tmp_path / "evil.pt")
    out = tmp_path / "pred"
    r = invoke("predict", sample_store, out, "--checkpoint", tmp_path / "evil.pt", "--sequences", "07", "--quiet")
    assert (r.exit_code, r.stderr) == (2, (
        f"error: {tmp_path / 'evil.pt'} is not a readable torch checkpoint (it holds objects other than tensors and "
        "plain values, which hapose does not load: a checkpoint is data, not code)\n"))
    assert not target.exists() and not out.exists()
    del ckpt["store_fingerprint"]
    torch.save(ckpt, tmp_path / "cut.pt")
    r = invoke("predict", sample_store, out, "--checkpoint", tmp_path / "cut.pt", "--sequences", "07", "--quiet")
    assert (r.exit_code, r.stderr) == (
        2, f"error: {tmp_path / 'cut.pt'} records no store_fingerprint (the training store's); it is damaged\n")
    assert not out.exists()


@pytest.mark.kitti
def test_predict_takes_its_section_and_the_refinement_from_config_and_set(sample_store, checkpoint, tmp_path):
    (tmp_path / "p.yaml").write_text("predict:\n  stride: 2\n  refine:\n    max_distance: 0.8\n")
    out = tmp_path / "pred"
    r = invoke("predict", sample_store, out, "--checkpoint", checkpoint, "--sequences", "07", "--quiet",
               "--config", tmp_path / "p.yaml", "--set", "refine.offsets=[1, 2]", "--window", 4)
    assert r.exit_code == 0, r.output
    params = json.loads((out / "run.json").read_text())["parameters"]
    assert (params["window"], params["stride"]) == (4, 2)
    assert (params["refine"]["max_distance"], params["refine"]["offsets"]) == (0.8, [1, 2])
    assert json.loads((out / "run.json").read_text())["sequences"]["07"]["refine"]["pairs"] == 9 + 8
    r = invoke("predict", sample_store, tmp_path / "bad", "--checkpoint", checkpoint, "--set", "refine.radius=2")
    assert r.exit_code == 2
    assert r.stderr.startswith("error: --set refine.radius=2: unknown key refine.radius; refine has: method, ")
    assert not (tmp_path / "bad").exists()


@pytest.mark.kitti
def test_predict_and_baseline_never_replace_ground_truth(kitti_sample, sample_store, checkpoint, tmp_path):
    """Issue 27's case: an OUT_DIR that is a folder of GT poses (``poses/07.txt``, no hapose
    run.json) is refused, naming the file, and the GT is left as it was."""
    import shutil

    gt = tmp_path / "poses"
    gt.mkdir()
    shutil.copy(kitti_sample / "poses" / "07.txt", gt / "07.txt")
    before = (gt / "07.txt").read_bytes()
    line = (f"error: {gt / '07.txt'} was not written by hapose ({gt} holds no run.json of a hapose run), and a "
            "trajectory file hapose did not write is never replaced; choose another OUT_DIR\n")
    r = invoke("predict", sample_store, gt, "--checkpoint", checkpoint, "--sequences", "07", "--quiet")
    assert (r.exit_code, r.stderr) == (2, line)
    r = invoke("baseline", "kiss-icp", kitti_sample, gt, "--sequences", "07", "-q")
    assert (r.exit_code, r.stderr) == (2, line)
    assert (gt / "07.txt").read_bytes() == before and sorted(p.name for p in gt.iterdir()) == ["07.txt"]
