"""Resuming a write (:mod:`hapose.store.resume`): a complete sequence is skipped, a partial one
resumes from its unflagged shards, other source files are refused, a killed writer's partial files
go, and missing scans keep their reasons until the sequence is complete."""

from __future__ import annotations

import numpy as np
import pytest
from tiny_stores import fake_result, fill, meta, tiny_config

from hapose.errors import StoreError, StoreMismatchError
from hapose.preprocess import PreprocessConfig, ScanResult
from hapose.store import PoseStore, SequenceMeta, StoreWriter, write_shard
from hapose.store.schema import shard_bounds


def test_complete_sequence_is_skipped_and_partial_resumes(tmp_path):
    cfg = tiny_config(S=2)
    m = meta(7)
    w = StoreWriter(tmp_path, cfg)
    assert w.plan_sequence(m) == [0, 1, 2, 3]
    rng = np.random.default_rng(0)
    write_shard(str(tmp_path), "00", 2, 2, 7, [fake_result(rng, 16, 3), fake_result(rng, 16, 4)])
    w.close()  # its lock released, as at the end of an interrupted run
    # A new writer, as after an interruption: only the unfinished shards are left.
    w2 = StoreWriter(tmp_path, cfg)
    assert w2.plan_sequence(m) == [0, 1, 3]
    with pytest.raises(StoreError) as exc:
        w2.finish_sequence("00")
    assert str(exc.value) == f"sequence 00 in {tmp_path} has unwritten shards [0, 1, 3]"
    with pytest.raises(StoreError) as exc:
        PoseStore(tmp_path).sequence("00")
    assert "is incomplete" in str(exc.value)
    for k in (0, 1, 3):
        a, b = shard_bounds(k, 7, 2)
        write_shard(str(tmp_path), "00", k, 2, 7, [fake_result(rng, 16, 2) for _ in range(a, b)])
    w2.finish_sequence("00")
    w2.close()
    assert StoreWriter(tmp_path, cfg).plan_sequence(m) == []


def test_other_source_refused(tmp_path):
    cfg = tiny_config()
    fill(tmp_path, cfg, meta(), np.random.default_rng(0))
    other = SequenceMeta(**{**meta().__dict__, "source_fingerprint": "sha256:changed"})
    with pytest.raises(StoreMismatchError) as exc:
        StoreWriter(tmp_path, cfg).plan_sequence(other)
    assert str(exc.value) == (
        f"sequence 00 in {tmp_path} was built from other source files (fingerprint sha256:src, now "
        "sha256:changed); write to a new store or pass --overwrite"
    )


def test_partial_files_from_a_killed_writer_are_removed(tmp_path):
    cfg = tiny_config()
    fill(tmp_path, cfg, meta(), np.random.default_rng(0))
    leftover = tmp_path / "00" / "points" / "c" / "0" / "0" / "0.0123abcd.partial"
    leftover.write_bytes(b"half")
    StoreWriter(tmp_path, cfg)
    assert not leftover.exists()


def test_finishing_a_sequence_removes_a_lost_workers_partial_files(tmp_path):
    cfg = tiny_config()
    m = meta()
    w = StoreWriter(tmp_path, cfg)
    rng = np.random.default_rng(0)
    for k in w.plan_sequence(m):
        a, b = shard_bounds(k, m.num_scans, 3)
        write_shard(str(tmp_path), "00", k, 3, m.num_scans, [fake_result(rng, 16, 4) for _ in range(a, b)])
    # What a worker killed while writing shard 1 leaves, another worker having written it since.
    leftover = tmp_path / "00" / "points" / "c" / "1" / "0" / "0.0123abcd0123abcd0123abcd0123abcd.partial"
    leftover.write_bytes(b"half")
    w.finish_sequence("00")
    assert not leftover.exists()
    assert PoseStore(tmp_path).verify() == {"00": 7}


# --- missing scans and their reasons in the sequence's record ---------------------------------------
# ``missing_frames`` is what ``scan_ok`` says, and every missing frame has a reason.


def _meta(**kw) -> SequenceMeta:
    return SequenceMeta(name="00", frame_ids=np.arange(4, dtype=np.int64), timestamps=np.arange(4) * 0.1,
                        T_cam0_velo=np.eye(4), poses_velo=None, source_fingerprint="sha256:src", **kw)


def _scan(n=5, P=8) -> ScanResult:
    pts = np.zeros((P, 7), np.float32)
    pts[:n] = 1.0
    return ScanResult(points=pts, num_points=n, ground_plane=np.zeros(4))


def _write(tmp_path, meta, results, record=None):
    cfg = PreprocessConfig.model_validate({"padding": {"max_points": 8}, "store": {"scans_per_shard": 4}})
    w = StoreWriter(tmp_path, cfg)
    assert w.plan_sequence(meta) == [0]
    write_shard(str(tmp_path), "00", 0, 4, 4, results)
    if record:
        w.record_missing("00", record)
    w.finish_sequence("00")
    return PoseStore(tmp_path).sequence("00")


def test_reasons_of_broken_and_of_unusable_scans(tmp_path):
    meta = _meta(missing=(0,), missing_reasons={0: "a.bin is empty"})
    seq = _write(tmp_path, meta, [None, _scan(), None, _scan()], record={2: "c.bin keeps 0 points"})
    assert seq.entry["missing_frames"] == [0, 2]
    assert seq.entry["missing_reasons"] == {"0": "a.bin is empty", "2": "c.bin keeps 0 points"}
    assert PoseStore(tmp_path).summary()["sequences"][0]["missing_reasons"] == seq.entry["missing_reasons"]


def test_a_reason_lost_by_an_interrupted_run_is_named_as_such(tmp_path):
    """A run killed after a shard was written and before the driver recorded its reasons: the
    re-run only finishes the sequence, and the scan is still missing, with that said."""
    seq = _write(tmp_path, _meta(), [_scan(), None, _scan(), _scan()])
    assert seq.entry["missing_frames"] == [1]
    assert seq.entry["missing_reasons"] == {
        "1": "unusable after preprocessing (its reason was lost by an interrupted run)"
    }
