"""The parallel preprocess pipeline on the real KITTI sample."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hapose.datasets import open_kitti
from hapose.pipelines.cluster import dask_client
from hapose.pipelines.preprocess import run_preprocess
from hapose.preprocess import load_preprocess_config, preprocess_scan
from hapose.store import PoseStore

pytestmark = pytest.mark.kitti


def tree_bytes(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def fast():
    return load_preprocess_config("fast")


@pytest.fixture(scope="module")
def parallel_store(kitti_sample, fast, dask_client, tmp_path_factory):
    loc = tmp_path_factory.mktemp("parallel") / "store"
    report = run_preprocess(kitti_sample, loc, config=fast, sequences="00,07", client=dask_client, progress=False)
    assert report.workers == 2 and report.scans_written == 21
    return loc


def test_parallel_write_equals_serial_computation(parallel_store, kitti_sample, fast):
    ps = PoseStore(parallel_store)
    for seq in open_kitti(kitti_sample, "00,07"):
        stored = ps.sequence(seq.name)
        for i in range(len(seq)):
            r = preprocess_scan(seq.load_scan(i), int(seq.frame_ids[i]), fast)
            np.testing.assert_array_equal(stored.points[i], r.points, err_msg=f"{seq.name}/{i}")
            assert stored.num_points[i] == r.num_points
            np.testing.assert_array_equal(stored.array("ground_plane")[i], r.ground_plane.astype(np.float32))
        np.testing.assert_array_equal(stored.poses_velo, seq.poses_velo)
        np.testing.assert_array_equal(stored.array("timestamps"), seq.timestamps)
        np.testing.assert_array_equal(stored.T_cam0_velo, seq.T_cam0_velo)
    assert ps.verify() == {"00": 11, "07": 10}


def test_store_bytes_do_not_depend_on_worker_count(parallel_store, kitti_sample, fast, tmp_path):
    loc = tmp_path / "one-worker"
    with dask_client(workers=1) as client:
        report = run_preprocess(kitti_sample, loc, config=fast, sequences="00,07", client=client, progress=False)
    assert report.workers == 1
    assert tree_bytes(loc) == tree_bytes(parallel_store)


def test_rerun_skips_complete_sequences(parallel_store, kitti_sample, fast):
    before = tree_bytes(parallel_store)
    report = run_preprocess(kitti_sample, parallel_store, config=fast, sequences="00,07", workers=1, progress=False)
    assert report.scans_written == 0
    assert {n: s["status"] for n, s in report.sequences.items()} == {"00": "skipped", "07": "skipped"}
    assert tree_bytes(parallel_store) == before


def test_sigkill_then_resume_gives_the_uninterrupted_store(kitti_sample, tmp_path):
    """Kill a running ``hapose preprocess`` (the whole process group, workers included) after its
    first shard, re-run it, and compare with an uninterrupted run byte for byte."""
    cmd = [sys.executable, "-m", "hapose.cli.app", "preprocess", str(kitti_sample), None,
           "--sequences", "00,03,05,07", "--config", "fast", "--workers", "1", "--quiet"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}

    def run(store):
        c = list(cmd)
        c[5] = str(store)
        return c

    killed = tmp_path / "killed"
    proc = subprocess.Popen(
        run(killed), env=env, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if any(killed.glob("*/shard_done/c/*")):
            break
        time.sleep(0.02)
    assert proc.poll() is None, "preprocess ended before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    ps = PoseStore(killed)
    states = {n: ps.sequence(n, require_complete=False).complete for n in ps.sequence_names}
    assert not all(states.values()), f"nothing left to resume: {states}"

    subprocess.run(run(killed), env=env, check=True, capture_output=True)
    clean = tmp_path / "clean"
    subprocess.run(run(clean), env=env, check=True, capture_output=True)
    assert tree_bytes(killed) == tree_bytes(clean)
    assert PoseStore(killed).verify() == {"00": 11, "03": 10, "05": 10, "07": 10}


def test_ctrl_c_is_one_line_exit_130_and_the_store_resumes(kitti_sample, tmp_path):
    """Ctrl-C at a terminal signals the whole foreground process group, dask's workers included:
    one line and exit code 130, no worker traceback, and the same command finishes the store."""
    store = tmp_path / "store"
    cmd = [sys.executable, "-m", "hapose.cli.app", "preprocess", str(kitti_sample), str(store),
           "--sequences", "07", "--config", "fast", "--workers", "1", "--quiet"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    # As in a terminal's foreground job: a shell that runs the suite in the background (`cmd &`)
    # ignores SIGINT, and a child would inherit that and never see the Ctrl-C.
    proc = subprocess.Popen(
        cmd, env=env, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None and not any(store.glob("*/shard_done/c/*")):
        time.sleep(0.02)
    assert proc.poll() is None, "preprocess ended before it could be interrupted"
    os.killpg(proc.pid, signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert err == "interrupted: re-run the same command to resume\n"
    assert PoseStore(store).complete_sequences == []
    subprocess.run(cmd, env=env, check=True, capture_output=True)
    assert PoseStore(store).verify() == {"07": 10}
