"""The writer (:class:`hapose.store.StoreWriter`) writes only into a new or empty folder or a hapose
store, ``--overwrite`` deletes only what a hapose store holds (a store of another config, or the
sequences written again), and a location that cannot be a store says why."""

from __future__ import annotations

import errno
import os
from pathlib import Path

import numpy as np
import pytest
import zarr
from tiny_stores import fill, meta, tiny_config

from hapose.errors import StoreError, StoreMismatchError
from hapose.preprocess import PreprocessConfig, ScanResult
from hapose.store import PoseStore, SequenceMeta, StoreWriter, write_shard
from hapose.store.lock import LOCK_NAME
from hapose.store.schema import shard_bounds


def cfg(P=8) -> PreprocessConfig:
    return PreprocessConfig.model_validate({"padding": {"max_points": P}, "store": {"scans_per_shard": 2}})


def write_sequence(location: Path, config: PreprocessConfig, name: str = "00", F: int = 3) -> None:
    poses = np.tile(np.eye(4), (F, 1, 1))
    meta = SequenceMeta(name=name, frame_ids=np.arange(F), timestamps=np.arange(F) * 0.1, T_cam0_velo=np.eye(4),
                        poses_velo=poses, source_fingerprint="sha256:x")
    P = config.padding.max_points
    with StoreWriter(location, config) as w:
        for k in w.plan_sequence(meta):
            results = [ScanResult(points=np.ones((P, 7), np.float32), num_points=P, ground_plane=np.zeros(4))
                       for _ in range(*shard_bounds(k, F, 2))]
            write_shard(str(location), name, k, 2, F, results)
        w.finish_sequence(name)


def snapshot(root: Path) -> dict[str, bytes | None]:
    """Every file and folder under ``root`` with its bytes (None for a folder)."""
    return {str(p.relative_to(root)): (p.read_bytes() if p.is_file() else None) for p in sorted(root.rglob("*"))}


def user_folder(root: Path) -> Path:
    (root / "sub").mkdir(parents=True)
    (root / "notes.txt").write_text("my notes\n")
    (root / "data.csv").write_text("a,b\n1,2\n")
    (root / "sub" / "x.bin").write_bytes(b"\x00\x01")
    return root


@pytest.mark.parametrize("overwrite", [False, True])
def test_a_folder_that_is_not_a_store_is_refused_and_kept(tmp_path, overwrite):
    folder = user_folder(tmp_path / "mine")
    before = snapshot(folder)
    with pytest.raises(StoreError) as exc:
        StoreWriter(folder, cfg(), overwrite=overwrite)
    assert str(exc.value) == (
        f"{folder} is a folder that is not a hapose store (it holds data.csv, notes.txt, sub); "
        "choose a new or empty folder"
    )
    assert snapshot(folder) == before  # byte for byte, and no lock file or zarr.json added


@pytest.mark.parametrize("overwrite", [False, True])
def test_an_unrelated_zarr_group_is_refused_and_kept(tmp_path, overwrite):
    group = zarr.open_group(str(tmp_path / "other.zarr"), mode="w")
    group.attrs["project"] = "not hapose"
    group.create_array("a", data=np.arange(5))
    before = snapshot(tmp_path / "other.zarr")
    with pytest.raises(StoreError) as exc:
        StoreWriter(tmp_path / "other.zarr", cfg(), overwrite=overwrite)
    assert str(exc.value) == f"{tmp_path / 'other.zarr'} is a zarr group but not a hapose store; choose another path"
    assert snapshot(tmp_path / "other.zarr") == before


def test_overwrite_deletes_only_what_the_store_holds(tmp_path):
    store = tmp_path / "s.zarr"
    write_sequence(store, cfg(P=8), "00")
    write_sequence(store, cfg(P=8), "01")
    (store / "README.txt").write_text("shared by the team\n")
    user_folder(store / "notes")
    foreign = {k: v for k, v in snapshot(store).items() if k == "README.txt" or k.startswith("notes")}
    w = StoreWriter(store, cfg(P=16), overwrite=True)  # another config: the store is replaced
    w.close()
    after = snapshot(store)
    assert {k: v for k, v in after.items() if k in foreign} == foreign
    assert sorted(after) == sorted([*foreign, "zarr.json"])
    ps = PoseStore(store)
    assert ps.sequence_names == [] and ps.config.padding.max_points == 16


def test_overwrite_of_one_sequence_keeps_foreign_files(tmp_path):
    store = tmp_path / "s.zarr"
    write_sequence(store, cfg(), "00")
    (store / "README.txt").write_text("kept\n")
    w = StoreWriter(store, cfg(), overwrite=True)
    w.close()
    write_sequence(store, cfg(), "00")
    assert (store / "README.txt").read_text() == "kept\n"
    assert PoseStore(store).verify() == {"00": 3}


def test_a_foreign_folder_named_like_a_sequence_is_not_replaced(tmp_path):
    store = tmp_path / "s.zarr"
    StoreWriter(store, cfg()).close()
    user_folder(store / "00")
    before = snapshot(store / "00")
    with pytest.raises(StoreError) as exc:
        write_sequence(store, cfg(), "00")
    assert str(exc.value) == (
        f"{store}/00 is not a sequence group hapose wrote; move it out of the store or write to another store"
    )
    assert snapshot(store / "00") == before


def test_hapose_leftovers_alone_count_as_empty(tmp_path):
    folder = tmp_path / "s.zarr"
    folder.mkdir()
    (folder / "zarr.0123456789abcdef0123456789abcdef.partial").write_bytes(b"half")
    StoreWriter(folder, cfg()).close()
    assert sorted(p.name for p in folder.iterdir()) == ["zarr.0123456789abcdef0123456789abcdef.partial", "zarr.json"]
    assert PoseStore(folder).sequence_names == []


def test_a_store_path_that_cannot_be_a_store(tmp_path):
    (tmp_path / "file").write_text("x")
    for location, line in (
        (tmp_path / "file", f"{tmp_path / 'file'} is a file; a store is a folder (choose another location)"),
        (tmp_path / "file" / "s.zarr",
         f"{tmp_path / 'file' / 's.zarr'} cannot be a store ({tmp_path / 'file'} is a file, not a folder); "
         "choose another location"),
        (Path("/proc/hapose-test.zarr"),
         "/proc/hapose-test.zarr is under /proc, a virtual file system of the kernel that cannot hold a store; "
         "choose a folder on a disk"),
        (Path("/proc/self"),
         "/proc/self is under /proc, a virtual file system of the kernel that cannot hold a store; "
         "choose a folder on a disk"),
    ):
        with pytest.raises(StoreError) as exc:
            StoreWriter(location, cfg())
        assert str(exc.value) == line


def test_permission_and_read_only_errors_say_so(tmp_path, monkeypatch):
    """As root (CI, this machine), chmod 000 does not stop reads and a read-only mount needs
    privileges a test does not take: the errors the kernel gives are raised by hand here."""
    folder = tmp_path / "locked"
    folder.mkdir()

    def denied(path):
        raise PermissionError(errno.EACCES, "Permission denied", str(path))

    monkeypatch.setattr(os, "listdir", denied)
    with pytest.raises(StoreError) as exc:
        StoreWriter(folder, cfg())
    assert str(exc.value) == f"{folder} cannot be read (permission denied); choose another location"
    monkeypatch.undo()

    def read_only(self, *args, **kwargs):
        raise OSError(errno.EROFS, "Read-only file system", str(self))

    monkeypatch.setattr(Path, "mkdir", read_only)
    with pytest.raises(StoreError) as exc:
        StoreWriter(tmp_path / "new.zarr", cfg())
    assert str(exc.value) == (
        f"{tmp_path / 'new.zarr'} cannot be created (the file system is read-only); choose a writable location"
    )
    monkeypatch.undo()

    store = tmp_path / "s.zarr"
    write_sequence(store, cfg())
    before = snapshot(store)
    real_open = os.open

    def read_only_open(path, flags, *args):
        if flags & os.O_CREAT:
            raise OSError(errno.EROFS, "Read-only file system", str(path))
        return real_open(path, flags, *args)

    monkeypatch.setattr(os, "open", read_only_open)  # a store on a read-only mount: its lock is the first write
    with pytest.raises(StoreError) as exc:
        StoreWriter(store, cfg())
    assert str(exc.value) == f"{store} cannot be written (the file system is read-only); choose a writable location"
    assert snapshot(store) == before


def test_unknown_url_protocol(tmp_path):
    with pytest.raises(StoreError) as exc:
        StoreWriter("foo://bucket/s.zarr", cfg())
    assert str(exc.value).startswith("foo://bucket/s.zarr: unknown storage protocol 'foo'; fsspec knows: ")
    assert ", memory, " in str(exc.value) and ", s3, " in str(exc.value)
    with pytest.raises(StoreError) as exc2:
        PoseStore("foo://bucket/s.zarr")
    assert str(exc2.value) == str(exc.value)


def test_a_foreign_url_prefix_is_refused_and_kept():
    import fsspec

    fs = fsspec.filesystem("memory")
    fs.pipe_file("/hapose-test-foreign/notes.txt", b"mine")
    with pytest.raises(StoreError) as exc:
        StoreWriter("memory://hapose-test-foreign", cfg(), overwrite=True)
    assert str(exc.value) == (
        "memory://hapose-test-foreign is a folder that is not a hapose store (it holds notes.txt); "
        "choose a new or empty folder"
    )
    assert fs.cat_file("/hapose-test-foreign/notes.txt") == b"mine"
    assert not fs.exists(f"/hapose-test-foreign/{LOCK_NAME}")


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

