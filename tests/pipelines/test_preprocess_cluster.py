"""``hapose preprocess --scheduler`` on a real dask cluster (a scheduler and two worker processes on
loopback): the store is the local run's, byte for byte, and stays so when a worker dies mid-run."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from cluster import preprocess_args, start_cluster
from typer.testing import CliRunner

from hapose.cli.app import app
from hapose.pipelines.preprocess import run_preprocess
from hapose.preprocess import load_preprocess_config

#: 00 (11 scans) and 07 (10 scans) of the sample (preprocess_args): 6 shards of at most 4 scans.
SEQUENCES = "00,07"
SHARDS = 6


def tree_bytes(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def on_cluster(kitti_sample: Path, store: Path, address: str) -> list[str]:
    return [*preprocess_args(kitti_sample, store), "--scheduler", address]


@pytest.fixture(scope="module")
def local_store(kitti_sample, dask_client, tmp_path_factory) -> Path:
    """The same sequences preprocessed by a local cluster."""
    loc = tmp_path_factory.mktemp("local") / "store"
    report = run_preprocess(kitti_sample, loc, config=load_preprocess_config("fast"), sequences=SEQUENCES,
                            client=dask_client, progress=False)
    assert report.scans_written == 21
    return loc


@pytest.mark.kitti
@pytest.mark.slow
def test_store_from_a_cluster_equals_the_local_one(dask_cluster, local_store, kitti_sample, tmp_path):
    store = tmp_path / "store"
    before = dask_cluster.executed()
    r = CliRunner().invoke(app, on_cluster(kitti_sample, store, dask_cluster.address), catch_exceptions=False)
    assert r.exit_code == 0, r.output
    lines = r.stdout.splitlines()
    assert lines[:2] == ["sequence 00: 11 scans, written", "sequence 07: 10 scans, written"]
    assert lines[2].startswith(f"wrote 21 scans to {store} in ") and lines[2].endswith(" scans/s, 2 workers)")
    assert tree_bytes(store) == tree_bytes(local_store)
    # Every scan task and every shard task ran on the cluster's workers, some on each.
    executed = {name: n - before[name] for name, n in dask_cluster.executed().items()}
    assert sum(executed.values()) == 21 + SHARDS and min(executed.values()) > 0, executed


@pytest.fixture
def own_cluster(tmp_path):
    """A cluster for this test alone, which kills one of its workers."""
    with start_cluster(tmp_path / "dask-cluster", n_workers=2) as cluster:
        yield cluster


@pytest.mark.kitti
@pytest.mark.slow
def test_a_worker_killed_mid_run_leaves_the_same_store(own_cluster, local_store, kitti_sample, tmp_path):
    """SIGKILL one worker (and its nanny) once a shard is written and while it holds work: the
    other finishes the run, no shard written before the kill is written again, and the store is
    the local run's."""
    store = tmp_path / "store"
    proc = subprocess.Popen(
        [sys.executable, "-m", "hapose.cli.app", *on_cluster(kitti_sample, store, own_cluster.address)],
        env={**os.environ, "PYTHONUNBUFFERED": "1"}, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        deadline = time.monotonic() + 120
        while True:
            assert proc.poll() is None, "preprocess ended before a worker could be killed"
            assert time.monotonic() < deadline, "no shard written in 120 s"
            done = sorted(store.glob("*/shard_done/c/*"))
            # Checked in this order, the shards seen done were done before the kill, and the
            # victim still has tasks when it dies (the last shard is never done before its scans).
            if done and own_cluster.processing("worker-1"):
                break
            time.sleep(0.02)
        written = {p: p.stat().st_ino for p in done}  # zarr replaces a file whenever it writes it
        own_cluster.kill_worker("worker-1")
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert len(done) < SHARDS
    assert proc.returncode == 0, err
    assert out.splitlines()[2].startswith(f"wrote 21 scans to {store} in ")
    assert list(own_cluster.executed()) == ["worker-0"]
    assert {p: p.stat().st_ino for p in written} == written
    assert tree_bytes(store) == tree_bytes(local_store)


def test_a_scheduler_that_does_not_answer_is_one_line_and_no_store(tiny_kitti, tmp_path):
    with socket.socket() as s:  # a loopback port nothing listens on
        s.bind(("127.0.0.1", 0))
        address = f"tcp://127.0.0.1:{s.getsockname()[1]}"
    store = tmp_path / "store"
    r = CliRunner().invoke(app, ["preprocess", str(tiny_kitti), str(store), "--scheduler", address, "-q"])
    assert (r.exit_code, r.stderr) == (
        2,
        f"error: --scheduler {address}: no dask scheduler answers there (Connection refused); start one with "
        "'dask scheduler' (docs/scale-out.md) or give the address it printed\n",
    )
    assert not store.exists()
