"""The shard task (:func:`hapose.store.write_shard`): one whole shard, written once."""

from __future__ import annotations

import numpy as np
import zarr
from tiny_stores import fake_result, meta, tiny_config

from hapose.store import StoreWriter, write_shard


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

