"""What the store's errors tell the user to run (:mod:`hapose.store.advice`): the rebuild of a
damaged sequence names its preset."""

from __future__ import annotations

from hapose.store import PoseStore, StoreWriter


def test_a_preset_store_names_its_preset(tmp_path):
    from hapose.preprocess import load_preprocess_config
    from hapose.store.advice import rebuild_advice

    cfg = load_preprocess_config("fast")
    StoreWriter(tmp_path / "s.zarr", cfg).close()
    attrs = PoseStore(tmp_path / "s.zarr").attrs
    assert rebuild_advice(str(tmp_path / "s.zarr"), "07", attrs) == (
        f"rebuild it with 'hapose preprocess KITTI_ROOT {tmp_path / 's.zarr'} --sequences 07 --overwrite --config fast'"
    )
