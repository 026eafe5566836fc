"""``inspect --verify`` (:mod:`hapose.store.verify`): every scan and metadata array against its hashes."""

from __future__ import annotations

import numpy as np
import pytest
import zarr
from tiny_stores import REBUILD, fill, meta, tiny_config

from hapose.errors import IntegrityError
from hapose.store import PoseStore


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

