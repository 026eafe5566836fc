"""One writer per store: the lock file, refusal naming the holder, stale takeover, release."""

from __future__ import annotations

import json
import logging
import os
import socket
import subprocess
import sys

import pytest

from hapose.errors import StoreLockedError, StoreMismatchError
from hapose.preprocess import PreprocessConfig
from hapose.store import PoseStore, StoreWriter
from hapose.store.lock import LOCK_NAME, StoreLock


def cfg(P=8) -> PreprocessConfig:
    return PreprocessConfig.model_validate({"padding": {"max_points": P}})


def dead_pid() -> int:
    """The pid of a process that ran on this host and is gone (reaped)."""
    child = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True,
                           check=True)
    return int(child.stdout)


def held_line(store, record) -> str:
    return (
        f"{store} is being written by another hapose process (pid {record['pid']} on {record['host']}, since "
        f"{record['since']}); wait for it to finish, or if that process is no longer running, delete "
        f"{store / LOCK_NAME} and run again"
    )


def test_the_lock_file_names_its_holder_and_goes_at_release(tmp_path):
    with StoreLock(tmp_path) as lock:
        record = json.loads((tmp_path / LOCK_NAME).read_text())
        assert {k: record[k] for k in ("host", "pid")} == {"host": socket.gethostname(), "pid": os.getpid()}
        assert record["since"].endswith("+00:00") and record["token"] == lock.record["token"]
    assert not (tmp_path / LOCK_NAME).exists()


def test_a_second_writer_is_refused_naming_the_holder(tmp_path):
    StoreWriter(tmp_path / "s.zarr", cfg()).close()
    with StoreLock(tmp_path / "s.zarr") as lock:
        with pytest.raises(StoreLockedError) as exc:
            StoreWriter(tmp_path / "s.zarr", cfg())
        assert str(exc.value) == held_line(tmp_path / "s.zarr", lock.record)
        PoseStore(tmp_path / "s.zarr").summary()  # readers never need the lock


def test_a_writer_holds_the_lock_until_closed_even_on_errors(tmp_path):
    store = tmp_path / "s.zarr"
    with StoreWriter(store, cfg()) as w:
        assert json.loads((store / LOCK_NAME).read_text())["token"] == w._lock.record["token"]
        with pytest.raises(StoreLockedError):
            StoreWriter(store, cfg())
    assert not (store / LOCK_NAME).exists()
    with pytest.raises(StoreMismatchError):
        StoreWriter(store, cfg(P=16))  # refused after taking the lock: given back
    assert not (store / LOCK_NAME).exists()
    w = StoreWriter(store, cfg())
    del w  # a writer dropped without close() gives its lock back too
    assert not (store / LOCK_NAME).exists()


def test_a_stale_lock_of_a_dead_process_is_taken_over(tmp_path, caplog):
    store = tmp_path / "s.zarr"
    StoreWriter(store, cfg()).close()
    pid = dead_pid()
    stale = {"host": socket.gethostname(), "pid": pid, "since": "2026-01-01T00:00:00+00:00", "token": "old"}
    (store / LOCK_NAME).write_text(json.dumps(stale))
    with caplog.at_level(logging.WARNING, logger="hapose.store.lock"):
        w = StoreWriter(store, cfg())
    assert caplog.messages == [
        f"{store / LOCK_NAME} was left by pid {pid} on {socket.gethostname()} (since 2026-01-01T00:00:00+00:00), "
        "which is no longer running; taking the lock over"
    ]
    assert json.loads((store / LOCK_NAME).read_text())["pid"] == os.getpid()
    w.close()
    assert not (store / LOCK_NAME).exists()


def test_a_reused_pid_is_not_the_holder(tmp_path, caplog):
    """The pid runs (this process) but started after the lock was taken: another process."""
    stale = {"host": socket.gethostname(), "pid": os.getpid(), "since": "1970-01-01T00:00:00+00:00",
             "since_unix": 0.0, "token": "old"}
    (tmp_path / LOCK_NAME).write_text(json.dumps(stale))
    with caplog.at_level(logging.WARNING, logger="hapose.store.lock"), StoreLock(tmp_path) as lock:
        assert lock.held
    assert "which is no longer running; taking the lock over" in caplog.text


def test_locks_of_live_or_unknown_holders_are_respected(tmp_path):
    other = {"host": "another-host", "pid": 4242, "since": "2026-12-15T10:00:00+00:00", "token": "t"}
    (tmp_path / LOCK_NAME).write_text(json.dumps(other))
    with pytest.raises(StoreLockedError) as exc:
        StoreLock(tmp_path).acquire()
    assert str(exc.value) == (
        f"{tmp_path} is being written by another hapose process (pid 4242 on another-host, since "
        f"2026-12-15T10:00:00+00:00); wait for it to finish, or if that process is no longer running, delete "
        f"{tmp_path / LOCK_NAME} and run again"
    )
    (tmp_path / LOCK_NAME).write_text("")
    with pytest.raises(StoreLockedError) as exc:
        StoreLock(tmp_path).acquire()
    assert str(exc.value) == (
        f"{tmp_path} is locked by another writer ({tmp_path / LOCK_NAME} holds no valid lock record); if no "
        f"'hapose preprocess' is writing it, delete {tmp_path / LOCK_NAME} and run again"
    )
    assert (tmp_path / LOCK_NAME).read_text() == ""  # never removed by a refused writer


def test_release_leaves_a_lock_that_is_no_longer_its_own(tmp_path):
    lock = StoreLock(tmp_path).acquire()
    theirs = {"host": "h", "pid": 1, "since": "s", "token": "theirs"}
    (tmp_path / LOCK_NAME).write_text(json.dumps(theirs))
    lock.release()
    assert json.loads((tmp_path / LOCK_NAME).read_text()) == theirs
    assert sorted(p.name for p in tmp_path.iterdir()) == [LOCK_NAME]


def test_url_stores_are_locked_too():
    url = "memory://hapose-test-lock"
    StoreWriter(url, cfg()).close()
    with StoreWriter(url, cfg()) as w:
        with pytest.raises(StoreLockedError) as exc:
            StoreWriter(url, cfg())
        assert str(exc.value).startswith(f"{url} is being written by another hapose process (pid {os.getpid()} on ")
        assert str(exc.value).endswith(f"delete {url}/{LOCK_NAME} and run again")
        assert w._lock.held
    import fsspec

    assert not fsspec.filesystem("memory").exists(f"/hapose-test-lock/{LOCK_NAME}")


def test_a_folder_holding_only_a_lock_is_a_locked_empty_store(tmp_path):
    (tmp_path / "s.zarr").mkdir()
    with StoreLock(tmp_path / "s.zarr") as lock:
        with pytest.raises(StoreLockedError) as exc:
            StoreWriter(tmp_path / "s.zarr", cfg())
        assert str(exc.value) == held_line(tmp_path / "s.zarr", lock.record)


def test_preprocess_releases_the_lock_on_ctrl_c(tiny_kitti, tmp_path, monkeypatch):
    import hapose.pipelines.preprocess as pipeline

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(pipeline, "_write", interrupted)
    with pytest.raises(KeyboardInterrupt):
        pipeline.run_preprocess(tiny_kitti, tmp_path / "s.zarr", config=cfg(), progress=False)
    assert sorted(p.name for p in (tmp_path / "s.zarr").iterdir()) == ["zarr.json"]
