"""Opening a store for reading (:class:`hapose.store.PoseStore`): one line for what is not a store."""

from __future__ import annotations

import pytest
import zarr
from tiny_stores import tiny_config

from hapose.errors import StoreError, StoreNotFoundError
from hapose.store import PoseStore, StoreWriter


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

