"""Missing scans and their reasons in the sequence's record: ``missing_frames`` is what
``scan_ok`` says, and every missing frame has a reason."""

from __future__ import annotations

import numpy as np

from hapose.preprocess import PreprocessConfig, ScanResult
from hapose.store import PoseStore, SequenceMeta, StoreWriter, write_shard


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
