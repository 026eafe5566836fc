"""Store writer/reader: round trips, parallel = serial, byte identity, resume, refusals, integrity."""

from __future__ import annotations

import numpy as np
import pytest
import zarr
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hapose.errors import IntegrityError, StoreError, StoreMismatchError, StoreNotFoundError
from hapose.geometry import consecutive_relative
from hapose.preprocess import PreprocessConfig, ScanResult
from hapose.store import PoseStore, SequenceMeta, StoreWriter, write_shard
from hapose.store.schema import num_shards, shard_bounds

#: What a damaged sequence's error says to do, for a store of a config that is no preset.
REBUILD = (
    "rebuild it with 'hapose preprocess KITTI_ROOT {store} --sequences {seq} --overwrite --config CONFIG', CONFIG "
    "holding the store's preprocess_config ('hapose inspect {store} --json' shows it)"
)


def tiny_config(P=16, S=3, codec="zstd") -> PreprocessConfig:
    return PreprocessConfig.model_validate(
        {"padding": {"max_points": P}, "store": {"scans_per_shard": S, "codec": codec}}
    )


def meta(F=7, name="00", gt=True):
    poses = np.tile(np.eye(4), (F, 1, 1))
    poses[:, 0, 3] = np.arange(F) * 0.8
    return SequenceMeta(
        name=name,
        frame_ids=np.arange(F, dtype=np.int64) + 100,
        timestamps=np.arange(F) * 0.1,
        T_cam0_velo=np.eye(4),
        poses_velo=poses if gt else None,
        source_fingerprint="sha256:src",
    )


def fake_result(rng, P, n):
    pts = np.zeros((P, 7), np.float32)
    pts[:n] = rng.normal(size=(n, 7))
    return ScanResult(points=pts, num_points=n, ground_plane=np.array([0, 0, 1, 1.7]))


def fill(location, cfg, m, rng, skip=()):
    w = StoreWriter(location, cfg)
    pending = w.plan_sequence(m)
    results = {}
    for k in pending:
        a, b = shard_bounds(k, m.num_scans, cfg.store.scans_per_shard)
        rs = [
            None
            if i in skip
            else fake_result(rng, cfg.padding.max_points, int(rng.integers(0, cfg.padding.max_points + 1)))
            for i in range(a, b)
        ]
        results.update(zip(range(a, b), rs))
        write_shard(str(location), m.name, k, cfg.store.scans_per_shard, m.num_scans, rs)
    w.finish_sequence(m.name)
    return results


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    F=st.integers(1, 9),
    S=st.integers(1, 4),
    P=st.integers(1, 12),
    codec=st.sampled_from(["zstd", "blosc-lz4", "blosc-zstd"]),
    seed=st.integers(0, 10**6),
)
def test_round_trip(tmp_path_factory, F, S, P, codec, seed):
    loc = tmp_path_factory.mktemp("store")
    cfg = tiny_config(P, S, codec)
    m = meta(F)
    results = fill(loc, cfg, m, np.random.default_rng(seed))
    seq = PoseStore(loc).sequence("00")
    assert seq.complete and seq.num_scans == F
    for i, r in results.items():
        np.testing.assert_array_equal(seq.points[i], r.points)
        np.testing.assert_array_equal(seq.scan(i), r.points[: r.num_points])
    np.testing.assert_array_equal(seq.num_points, [r.num_points for r in results.values()])
    np.testing.assert_array_equal(seq.poses_velo, m.poses_velo)
    np.testing.assert_allclose(seq.array("relative_poses"), consecutive_relative(m.poses_velo))
    np.testing.assert_array_equal(seq.array("frame_ids"), m.frame_ids)
    assert seq.points.chunks == (1, P, 7) and seq.points.shards == (S, P, 7)
    assert np.asarray(seq.array("shard_done")).sum() == num_shards(F, S)
    assert PoseStore(loc).verify() == {"00": F}


def test_missing_scans_recorded(tmp_path):
    cfg = tiny_config()
    m = SequenceMeta(**{**meta(5).__dict__, "missing": (1, 3)})
    fill(tmp_path, cfg, m, np.random.default_rng(0), skip=(1, 3))
    ps = PoseStore(tmp_path)
    seq = ps.sequence("00")
    assert seq.array("scan_ok").tolist() == [True, False, True, False, True]
    assert seq.entry["missing_frames"] == [101, 103]
    assert seq.num_points[[1, 3]].tolist() == [0, 0]
    assert ps.summary()["sequences"][0]["missing_frames"] == [101, 103]


def test_sequence_without_gt(tmp_path):
    fill(tmp_path, tiny_config(), meta(4, gt=False), np.random.default_rng(0))
    seq = PoseStore(tmp_path).sequence("00")
    assert not seq.has_gt and "poses" not in seq.group


def test_other_config_refused_then_overwritten(tmp_path):
    fill(tmp_path, tiny_config(P=16), meta(), np.random.default_rng(0))
    with pytest.raises(StoreMismatchError) as exc:
        StoreWriter(tmp_path, tiny_config(P=32))
    assert str(exc.value) == (
        f"{tmp_path} was written with another preprocessing config (padding.max_points is 16 in the store, "
        "32 now); write to a new store or pass --overwrite to replace it"
    )
    w = StoreWriter(tmp_path, tiny_config(P=32), overwrite=True)
    assert w.sequences == {} and "00" not in w.root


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


def test_overwrite_with_the_same_config_replaces_only_the_sequences_written_again(tmp_path):
    cfg = tiny_config()
    kept = fill(tmp_path, cfg, meta(name="00"), np.random.default_rng(0))
    fill(tmp_path, cfg, meta(name="01"), np.random.default_rng(1))
    other = SequenceMeta(**{**meta(name="01").__dict__, "source_fingerprint": "sha256:changed"})
    w = StoreWriter(tmp_path, cfg, overwrite=True)
    assert w.plan_sequence(other) == [0, 1, 2]
    entry = w.sequences["01"]
    assert entry["source_fingerprint"] == "sha256:changed" and not entry["complete"]
    ps = PoseStore(tmp_path)
    assert ps.complete_sequences == ["00"]
    for i, r in kept.items():
        np.testing.assert_array_equal(ps.sequence("00").points[i], r.points)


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


def test_partial_files_from_a_killed_writer_are_removed(tmp_path):
    cfg = tiny_config()
    fill(tmp_path, cfg, meta(), np.random.default_rng(0))
    leftover = tmp_path / "00" / "points" / "c" / "0" / "0" / "0.0123abcd.partial"
    leftover.write_bytes(b"half")
    StoreWriter(tmp_path, cfg)
    assert not leftover.exists()


def test_a_shard_flagged_done_is_not_written_again(tmp_path):
    """As when dask runs a finished shard task again after losing its worker: nothing changes."""
    cfg = tiny_config(S=2)
    m = meta(4)
    w = StoreWriter(tmp_path, cfg)
    w.plan_sequence(m)
    rng = np.random.default_rng(0)
    first = [fake_result(rng, 16, 3), fake_result(rng, 16, 5)]
    assert write_shard(str(tmp_path), "00", 0, 2, 4, first) == 2
    points = tmp_path / "00" / "points" / "c" / "0" / "0" / "0"
    before = (points.read_bytes(), points.stat().st_ino)
    assert write_shard(str(tmp_path), "00", 0, 2, 4, [fake_result(rng, 16, 7), None]) == 0
    assert (points.read_bytes(), points.stat().st_ino) == before
    np.testing.assert_array_equal(zarr.open_group(str(tmp_path))["00"]["num_points"][:2], [3, 5])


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


def test_verify_detects_a_changed_scan(tmp_path):
    fill(tmp_path, tiny_config(), meta(), np.random.default_rng(0))
    arr = zarr.open_group(str(tmp_path), mode="r+")["00"]["points"]
    arr[4, 0, 0] = arr[4, 0, 0] + 1.0
    with pytest.raises(IntegrityError) as exc:
        PoseStore(tmp_path).verify()
    assert str(exc.value) == (
        f"{tmp_path}: scan 4 (frame 104) of sequence 00 does not match its checksum (chunk 00/points/c/1/0/0 is "
        f"damaged); {REBUILD.format(store=tmp_path, seq='00')}"
    )


def test_verify_detects_changed_poses(tmp_path):
    fill(tmp_path, tiny_config(), meta(), np.random.default_rng(0))
    arr = zarr.open_group(str(tmp_path), mode="r+")["00"]["poses"]
    arr[2, 0, 3] = 5.0
    with pytest.raises(IntegrityError, match="content fingerprint does not match"):
        PoseStore(tmp_path).verify()


def test_open_errors(tmp_path):
    with pytest.raises(StoreNotFoundError) as exc:
        PoseStore(tmp_path / "none")
    assert str(exc.value) == f"{tmp_path / 'none'} does not exist; create a store with 'hapose preprocess'"
    (tmp_path / "empty").mkdir()
    with pytest.raises(StoreError) as exc:
        PoseStore(tmp_path / "empty")
    assert str(exc.value) == f"{tmp_path / 'empty'} has no zarr.json; it is not a hapose store"
    zarr.open_group(str(tmp_path / "foreign"), mode="w").attrs["x"] = 1
    with pytest.raises(StoreError) as exc:
        PoseStore(tmp_path / "foreign")
    assert str(exc.value) == f"{tmp_path / 'foreign'} is not a hapose store (no 'hapose' format attribute)"
    with pytest.raises(StoreError) as exc:
        StoreWriter(tmp_path / "foreign", tiny_config())
    assert str(exc.value) == f"{tmp_path / 'foreign'} is a zarr group but not a hapose store; choose another path"


def test_fsspec_url(tmp_path):
    url = f"file://{tmp_path}/url-store"
    results = fill(url, tiny_config(), meta(4), np.random.default_rng(0))
    ps = PoseStore(url)
    np.testing.assert_array_equal(ps.sequence("00").points[2], results[2].points)
    assert ps.verify() == {"00": 4}
    assert ps.summary()["bytes_on_disk"] > 0


def test_fsspec_memory_url():
    url = "memory://hapose-test-store"
    results = fill(url, tiny_config(), meta(4), np.random.default_rng(1))
    ps = PoseStore(url)
    np.testing.assert_array_equal(ps.sequence("00").points[3], results[3].points)
    assert ps.verify() == {"00": 4}
    assert ps.summary()["bytes_on_disk"] > 0
