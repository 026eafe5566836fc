"""``hapose predict`` and ``hapose train`` on a damaged copy of the real sample's store: one line
naming the scan and its chunk, exit 2; ``predict --skip-bad-scans`` interpolates the damaged scans
and lists them in run.json."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from drives import tiny_run_yaml
from typer.testing import CliRunner

from hapose.cli.app import app
from hapose.trajectories import read_kitti_poses

runner = CliRunner()
pytestmark = pytest.mark.kitti

def tiny_yaml(workers: int) -> str:
    return tiny_run_yaml(batch_size=2, num_workers=workers, train_sequences=["03"], log_every=1)


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


def missing_line(store: Path, seq: str, scan: int, shard: int) -> str:
    return (
        f"{store}: scan {scan} (frame {scan}) of sequence {seq} is missing (chunk file {seq}/points/c/{shard}/0/0 does "
        f"not exist); check the store with 'hapose inspect {store} --verify' and rebuild it with 'hapose preprocess "
        f"KITTI_ROOT {store} --sequences {seq} --overwrite --config fast'"
    )


@pytest.fixture(scope="module")
def checkpoint(sample_store, tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("ckpt")
    (root / "tiny.yaml").write_text(tiny_yaml(0))
    r = invoke("train", sample_store, root / "run", "--config", root / "tiny.yaml", "--steps", 2, "--quiet")
    assert r.exit_code == 0, r.output
    return root / "run" / "checkpoints" / "last.pt"


@pytest.fixture
def damaged(sample_store, tmp_path) -> Path:
    """A copy of the sample store whose seq 03 lost its second shard (scans 4-7, fast preset)."""
    store = tmp_path / "damaged.zarr"
    shutil.copytree(sample_store, store)
    (store / "03" / "points" / "c" / "1" / "0" / "0").unlink()
    return store


def test_predict_refuses_a_damaged_scan(damaged, checkpoint, tmp_path):
    out = tmp_path / "pred"
    # the scans are read by DataLoader workers
    r = invoke("predict", damaged, out, "--checkpoint", checkpoint, "--sequences", "07,03", "--quiet")
    assert r.exit_code == 2
    assert r.stderr == f"error: {missing_line(damaged, '03', 4, 1)}\n"
    assert not (out / "03.txt").exists() and not (out / "run.json").exists()


def test_predict_skip_bad_scans_interpolates_them(damaged, checkpoint, tmp_path):
    out = tmp_path / "pred"
    r = invoke("predict", damaged, out, "--checkpoint", checkpoint, "--sequences", "03", "--skip-bad-scans", "--quiet")
    assert r.exit_code == 0, r.output
    warnings = [line for line in r.stderr.splitlines() if line.startswith("WARNING ")]
    assert warnings == [
        f"WARNING hapose.pipelines.predict: {missing_line(damaged, '03', i, 1)}; left out and interpolated "
        "(--skip-bad-scans)"
        for i in (4, 5, 6, 7)
    ]
    run = json.loads((out / "run.json").read_text())
    assert run["sequences"]["03"]["damaged_frames"] == [4, 5, 6, 7]
    assert run["sequences"]["03"]["missing_frames"] == []
    T = read_kitti_poses(out / "03.txt")
    assert T.shape == (10, 4, 4) and np.isfinite(T).all()


def test_predict_refuses_a_sequence_missing_an_array(sample_store, checkpoint, tmp_path):
    store = tmp_path / "s.zarr"
    shutil.copytree(sample_store, store)
    (store / "05" / "points" / "zarr.json").unlink()
    r = invoke("predict", store, tmp_path / "pred", "--checkpoint", checkpoint, "--quiet")
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: {store}: array points of sequence 05 cannot be opened (05/points/zarr.json does not exist); the "
        f"sequence is damaged, rebuild it with 'hapose preprocess KITTI_ROOT {store} --sequences 05 --overwrite "
        "--config fast'\n"
    )


@pytest.mark.parametrize("workers", [0, 1])
def test_train_refuses_a_damaged_scan(sample_store, tmp_path, workers):
    store = tmp_path / "damaged.zarr"
    shutil.copytree(sample_store, store)
    for shard in (0, 1, 2):  # every scan of 03, the one training sequence: the first window fails
        (store / "03" / "points" / "c" / str(shard) / "0" / "0").unlink()
    (tmp_path / "tiny.yaml").write_text(tiny_yaml(workers))
    r = invoke("train", store, tmp_path / "run", "--config", tmp_path / "tiny.yaml", "--steps", 2, "--quiet")
    assert r.exit_code == 2
    scan = int(re.match(rf"error: {re.escape(str(store))}: scan (\d+) ", r.stderr).group(1))
    assert r.stderr == f"error: {missing_line(store, '03', scan, scan // 4)}\n"
