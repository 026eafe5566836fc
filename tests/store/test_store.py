"""Round trips through the writer, the shard tasks and the reader: local folders and fsspec URLs."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from tiny_stores import fill, meta, tiny_config

from hapose.geometry import consecutive_relative
from hapose.store import PoseStore, SequenceMeta
from hapose.store.schema import num_shards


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

