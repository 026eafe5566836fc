"""Typed access to zarr nodes (:mod:`hapose.store.nodes`): a child of the kind it must be."""

from __future__ import annotations

import pytest
import zarr

from hapose.store.nodes import child_array, child_group, node_attrs


def test_a_child_of_the_other_kind_is_refused():
    root = zarr.open_group(zarr.storage.MemoryStore(), mode="w")
    root.create_group("00", attributes={"num_scans": 3})
    root.create_array("points", shape=(2,), dtype="int32")
    assert isinstance(child_array(root, "points"), zarr.Array)
    assert isinstance(child_group(root, "00"), zarr.Group)
    assert node_attrs(child_group(root, "00"))["num_scans"] == 3
    with pytest.raises(TypeError, match="is a zarr group, not an array"):
        child_array(root, "00")
    with pytest.raises(TypeError, match="is a zarr array, not a group"):
        child_group(root, "points")
    with pytest.raises(KeyError):
        child_array(root, "missing")
