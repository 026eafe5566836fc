"""``hapose preprocess`` / ``hapose inspect`` on folders that are not stores, locked stores, stores
that cannot be, and damaged stores: exit codes, the exact lines, the files kept."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from hapose.cli.app import app
from hapose.store import PoseStore
from hapose.store.lock import LOCK_NAME, StoreLock

runner = CliRunner()
REPO = Path(__file__).resolve().parents[2]


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


def snapshot(root: Path) -> dict[str, bytes | None]:
    return {str(p.relative_to(root)): (p.read_bytes() if p.is_file() else None) for p in sorted(root.rglob("*"))}


def rebuild(store, seq: str) -> str:
    return f"rebuild it with 'hapose preprocess KITTI_ROOT {store} --sequences {seq} --overwrite --config fast'"


@pytest.fixture(scope="module")
def tiny_drive(tmp_path_factory) -> Path:
    """A tiny synthetic KITTI tree (seq 00, 6 scans)."""
    import importlib.util

    # tests/conftest.py by path: "conftest" alone may name another folder's conftest module.
    spec = importlib.util.spec_from_file_location("hapose_tests_conftest", REPO / "tests" / "conftest.py")
    conftest = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(conftest)
    return conftest.write_kitti_tree(tmp_path_factory.mktemp("tiny") / "kitti", num_scans=6, points_per_scan=2000)


@pytest.fixture(scope="module")
def tiny_store(tiny_drive) -> Path:
    """The store of :func:`tiny_drive` (the fast preset: 4 scans a shard)."""
    store = tiny_drive.parent / "s.zarr"
    r = invoke("preprocess", tiny_drive, store, "--config", "fast", "--workers", "1", "--quiet")
    assert r.exit_code == 0, r.output
    return store


@pytest.fixture
def store(tiny_store, tmp_path) -> Path:
    shutil.copytree(tiny_store, tmp_path / "s.zarr")
    return tmp_path / "s.zarr"


@pytest.mark.parametrize("overwrite", [[], ["--overwrite"]])
def test_preprocess_refuses_a_folder_that_is_not_a_store(tiny_kitti, tmp_path, overwrite):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("notes\n")
    (mine / "data.csv").write_text("a,b\n")
    before = snapshot(mine)
    r = invoke("preprocess", tiny_kitti, mine, "--config", "fast", "--quiet", *overwrite)
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: {mine} is a folder that is not a hapose store (it holds data.csv, notes.txt); "
        "choose a new or empty folder\n"
    )
    assert snapshot(mine) == before


def test_preprocess_overwrite_keeps_what_is_not_the_stores(store, tiny_kitti):
    (store / "notes.txt").write_text("the team's notes\n")
    r = invoke("preprocess", tiny_kitti, store, "--config", "sim", "--workers", "1", "--overwrite", "--quiet")
    assert r.exit_code == 0, r.output
    assert (store / "notes.txt").read_text() == "the team's notes\n"
    assert PoseStore(store).config.correction.kitti_vertical_angle is False  # the sim preset's store now
    assert not (store / LOCK_NAME).exists()


def test_preprocess_while_another_process_writes(store, tiny_kitti):
    with StoreLock(store) as lock:
        r = invoke("preprocess", tiny_kitti, store, "--config", "fast", "--quiet")
        since = lock.record["since"]
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: {store} is being written by another hapose process (pid {os.getpid()} on {socket.gethostname()}, "
        f"since {since}); wait for it to finish, or if that process is no longer running, delete "
        f"{store / LOCK_NAME} and run again\n"
    )
    r = invoke("inspect", store, "--verify", "--quiet")  # readers never need the lock
    assert r.exit_code == 0


def test_preprocess_takes_over_a_stale_lock(store, tiny_drive):
    child = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    pid = int(child.stdout)  # a process that ran on this host and is gone
    stale = {"host": socket.gethostname(), "pid": pid, "since": "2026-12-01T08:00:00+00:00"}
    (store / LOCK_NAME).write_text(json.dumps(stale))
    r = invoke("preprocess", tiny_drive, store, "--config", "fast", "--quiet")
    assert r.exit_code == 0, r.output
    assert f"nothing to do: {store} already holds every sequence asked" in r.stdout
    assert (
        f"WARNING hapose.store.lock: {store / LOCK_NAME} was left by pid {pid} on {socket.gethostname()} (since "
        "2026-12-01T08:00:00+00:00), which is no longer running; taking the lock over"
    ) in r.stderr.splitlines()
    assert not (store / LOCK_NAME).exists()


@pytest.mark.kitti
@pytest.mark.skipif(not hasattr(signal, "SIGSTOP"), reason="needs POSIX job control signals")
def test_two_concurrent_preprocess_runs(kitti_sample, tmp_path):
    """The first run is paused (SIGSTOP) once it provably holds the lock, so the second one runs
    while the first is alive; then the first goes on and finishes, and the store verifies."""
    store = tmp_path / "s.zarr"
    cmd = [sys.executable, "-m", "hapose.cli.app", "preprocess", str(kitti_sample), str(store),
           "--sequences", "03,07", "--config", "fast", "--workers", "1", "--quiet"]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    first = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        record = None
        while record is None:  # waits for a condition, not for a time
            if first.poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"the first run ended before it was seen holding the lock: {first.communicate()}")
            try:
                record = json.loads((store / LOCK_NAME).read_text())
            except (FileNotFoundError, ValueError):
                time.sleep(0.005)
        assert record["pid"] == first.pid
        os.kill(first.pid, signal.SIGSTOP)
        second = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
        os.kill(first.pid, signal.SIGCONT)
        out, err = first.communicate(timeout=300)
    finally:
        if first.poll() is None:
            os.kill(first.pid, signal.SIGCONT)
            first.kill()
            first.wait()
    assert second.returncode == 2
    assert second.stderr == (
        f"error: {store} is being written by another hapose process (pid {first.pid} on {record['host']}, since "
        f"{record['since']}); wait for it to finish, or if that process is no longer running, delete "
        f"{store / LOCK_NAME} and run again\n"
    )
    assert first.returncode == 0, err
    assert "wrote 20 scans to" in out
    r = invoke("inspect", store, "--verify", "--quiet")
    assert r.exit_code == 0
    assert r.stdout.splitlines()[-1] == "verified: 20 scans of 2 sequences match their checksums and fingerprints"
    assert not (store / LOCK_NAME).exists()


def test_locations_that_cannot_be_stores(tiny_kitti, tmp_path):
    import fsspec

    known = ", ".join(sorted(fsspec.available_protocols()))
    (tmp_path / "file").write_text("x")
    for location, line in (
        ("foo://bucket/s.zarr", f"foo://bucket/s.zarr: unknown storage protocol 'foo'; fsspec knows: {known}"),
        ("/proc/hapose.zarr",
         "/proc/hapose.zarr is under /proc, a virtual file system of the kernel that cannot hold a store; "
         "choose a folder on a disk"),
        (tmp_path / "file" / "s.zarr",
         f"{tmp_path / 'file' / 's.zarr'} cannot be a store ({tmp_path / 'file'} is a file, not a folder); "
         "choose another location"),
    ):
        r = invoke("preprocess", tiny_kitti, location, "--config", "fast", "--quiet")
        assert r.exit_code == 2
        assert r.stderr == f"error: {line}\n"
    r = invoke("inspect", "foo://bucket/s.zarr")
    assert r.exit_code == 2
    assert r.stderr == f"error: foo://bucket/s.zarr: unknown storage protocol 'foo'; fsspec knows: {known}\n"


def test_inspect_verify_reports_a_deleted_chunk_file(store):
    (store / "00" / "points" / "c" / "1" / "0" / "0").unlink()  # scans 4 and 5
    r = invoke("inspect", store, "--verify", "--quiet")
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: {store}: scan 4 (frame 4) of sequence 00 is missing (chunk file 00/points/c/1/0/0 does not "
        f"exist); {rebuild(store, '00')}\n"
    )


def test_inspect_verify_reports_flipped_bytes(store):
    shard = store / "00" / "points" / "c" / "0" / "0" / "0"
    data = bytearray(shard.read_bytes())
    data[len(data) // 3] ^= 0xFF  # inside scan 1's compressed rows, which still decode
    shard.write_bytes(bytes(data))
    r = invoke("inspect", store, "--verify", "--quiet")
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: {store}: scan 1 (frame 1) of sequence 00 does not match its checksum (chunk 00/points/c/0/0/0 is "
        f"damaged); {rebuild(store, '00')}\n"
    )


def test_inspect_shows_a_sequence_missing_an_array_as_damaged(store):
    (store / "00" / "points" / "zarr.json").unlink()
    line = (
        f"error: {store}: array points of sequence 00 cannot be opened (00/points/zarr.json does not exist); the "
        f"sequence is damaged, {rebuild(store, '00')}\n"
    )
    r = invoke("inspect", store)
    assert r.exit_code == 2
    assert r.stderr == line
    assert r.stdout.splitlines()[-1].split()[:6] == ["00", "6", "0", "0", "yes", "DAMAGED"]
    r = invoke("inspect", store, "--verify", "--quiet")
    assert r.exit_code == 2
    assert r.stderr == line
