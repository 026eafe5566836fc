"""Reading a sequence (:class:`hapose.store.StoredSequence`): damaged stores are never read silently.
Every scan read is checked against its checksum, a deleted chunk file is missing (not zeros),
changed bytes are damage, a missing array fails the sequence; each is one line naming the store,
sequence, frame and chunk and what to do."""

from __future__ import annotations

import pickle
import shutil
from pathlib import Path

import numpy as np
import pytest
import zarr

from hapose.errors import DamagedScanError, HaposeError, IntegrityError
from hapose.preprocess import PreprocessConfig, ScanResult
from hapose.store import PoseStore, SequenceMeta, StoreWriter, write_shard
from hapose.store.schema import shard_bounds

F, P, S = 7, 16, 3  # scans 3, 4, 5 share shard 1: 00/points/c/1/0/0

#: What the errors say to do, for a store of a config that is no preset.
REBUILD = (
    "rebuild it with 'hapose preprocess KITTI_ROOT {store} --sequences 00 --overwrite --config CONFIG', CONFIG "
    "holding the store's preprocess_config ('hapose inspect {store} --json' shows it)"
)


def advice(store: Path, check: bool = True) -> str:
    rebuild = REBUILD.format(store=store)
    return f"check the store with 'hapose inspect {store} --verify' and {rebuild}" if check else rebuild


def make_store(location: Path) -> dict[int, np.ndarray]:
    """A sequence of F scans of 10 valid rows each (frames 100-106); returns the padded rows."""
    cfg = PreprocessConfig.model_validate({"padding": {"max_points": P}, "store": {"scans_per_shard": S}})
    poses = np.tile(np.eye(4), (F, 1, 1))
    poses[:, 0, 3] = np.arange(F) * 0.8
    meta = SequenceMeta(name="00", frame_ids=np.arange(F) + 100, timestamps=np.arange(F) * 0.1,
                        T_cam0_velo=np.eye(4), poses_velo=poses, source_fingerprint="sha256:src")
    rng = np.random.default_rng(0)
    rows = {}
    with StoreWriter(location, cfg) as w:
        for k in w.plan_sequence(meta):
            results = []
            for i in range(*shard_bounds(k, F, S)):
                rows[i] = np.zeros((P, 7), np.float32)
                rows[i][:10] = rng.normal(size=(10, 7))
                results.append(ScanResult(points=rows[i], num_points=10, ground_plane=np.array([0, 0, 1, 1.7])))
            write_shard(str(location), "00", k, S, F, results)
        w.finish_sequence("00")
    return rows


def flip_byte(path: Path, offset: int) -> None:
    data = bytearray(path.read_bytes())
    data[offset] ^= 0xFF
    path.write_bytes(bytes(data))


@pytest.fixture
def store(tmp_path) -> Path:
    make_store(tmp_path / "s.zarr")
    return tmp_path / "s.zarr"


def test_intact_scans_read_back(tmp_path):
    rows = make_store(tmp_path / "s.zarr")
    seq = PoseStore(tmp_path / "s.zarr").sequence("00")
    for i in range(F):
        np.testing.assert_array_equal(seq.scan(i), rows[i][:10])
        np.testing.assert_array_equal(seq.scan(i, check=False), rows[i][:10])
    with pytest.raises(IndexError):
        seq.scan(F)


def test_a_deleted_chunk_file_is_missing_not_zeros(store):
    (store / "00" / "points" / "c" / "1" / "0" / "0").unlink()
    seq = PoseStore(store).sequence("00")
    np.testing.assert_array_equal(seq.scan(2), seq.scan(2))  # the other shards still read
    with pytest.raises(DamagedScanError) as exc:
        seq.scan(4)
    assert str(exc.value) == (
        f"{store}: scan 4 (frame 104) of sequence 00 is missing (chunk file 00/points/c/1/0/0 does not exist); "
        f"{advice(store)}"
    )
    e = exc.value
    assert (e.sequence, e.index, e.frame, e.chunk) == ("00", 4, 104, "00/points/c/1/0/0")
    assert isinstance(e, IntegrityError) and isinstance(e, ValueError)
    with pytest.raises(DamagedScanError) as exc:
        PoseStore(store).verify()
    assert str(exc.value) == (
        f"{store}: scan 3 (frame 103) of sequence 00 is missing (chunk file 00/points/c/1/0/0 does not exist); "
        f"{advice(store, check=False)}"
    )


def test_a_deleted_count_chunk_is_missing(store):
    (store / "00" / "num_points" / "c" / "1").unlink()
    with pytest.raises(DamagedScanError) as exc:
        PoseStore(store).sequence("00").scan(5)
    assert str(exc.value) == (
        f"{store}: scan 5 (frame 105) of sequence 00 is missing (chunk file 00/num_points/c/1 does not exist); "
        f"{advice(store)}"
    )


def test_flipped_bytes_in_a_chunk_are_damage(store):
    shard = store / "00" / "points" / "c" / "1" / "0" / "0"
    intact = shard.read_bytes()
    flip_byte(shard, 200)  # inside scan 3's compressed rows: it decodes, to other numbers
    seq = PoseStore(store).sequence("00")
    seq.scan(4)
    with pytest.raises(DamagedScanError) as exc:
        seq.scan(3)
    assert str(exc.value) == (
        f"{store}: scan 3 (frame 103) of sequence 00 does not match its checksum (chunk 00/points/c/1/0/0 is "
        f"damaged); {advice(store)}"
    )
    shard.write_bytes(intact)
    flip_byte(shard, len(intact) - 10)  # the shard's index, guarded by crc32c: nothing of it decodes
    with pytest.raises(DamagedScanError) as exc:
        PoseStore(store).sequence("00").scan(5)
    assert str(exc.value) == (
        f"{store}: scan 5 (frame 105) of sequence 00 cannot be decoded (chunk 00/points/c/1/0/0 is damaged: "
        f"ValueError: Stored and computed checksum do not match); {advice(store)}"
    )
    with pytest.raises(DamagedScanError) as exc:
        PoseStore(store).verify()
    assert str(exc.value) == (
        f"{store}: scan 3 (frame 103) of sequence 00 cannot be decoded (chunk 00/points/c/1/0/0 is damaged: "
        f"ValueError: Stored and computed checksum do not match); {advice(store, check=False)}"
    )


def test_an_undecodable_count_chunk_is_named(store):
    flip_byte(store / "00" / "num_points" / "c" / "2", 0)  # zstd's magic number
    with pytest.raises(IntegrityError) as exc:
        PoseStore(store).sequence("00").scan(0)
    assert str(exc.value) == (
        f"{store}: chunk 00/num_points/c/2 of sequence 00 is damaged (RuntimeError: Zstd decompression error: "
        f"invalid input data); {advice(store)}"
    )


def test_changed_values_are_damage(store):
    arr = zarr.open_group(str(store), mode="r+")["00"]["points"]
    arr[6, 0, 0] = arr[6, 0, 0] + 1.0
    with pytest.raises(DamagedScanError) as exc:
        PoseStore(store).sequence("00").scan(6)
    assert str(exc.value) == (
        f"{store}: scan 6 (frame 106) of sequence 00 does not match its checksum (chunk 00/points/c/2/0/0 is "
        f"damaged); {advice(store)}"
    )


def test_damaged_metadata_fails_the_sequence(store, tmp_path):
    copy = tmp_path / "copy.zarr"
    shutil.copytree(store, copy)
    zarr.open_group(str(store), mode="r+")["00"]["poses"][2, 0, 3] = 5.0
    seq = PoseStore(store).sequence("00")
    line = (
        f"{store}: the content fingerprint does not match sequence 00's digests and metadata arrays (one of "
        f"digests, poses, relative_poses, timestamps, frame_ids, T_cam0_velo changed); {advice(store, check=False)}"
    )
    for read in (lambda: seq.poses_velo, lambda: PoseStore(store).sequence("00").scan(0)):
        with pytest.raises(IntegrityError) as exc:
            read()
        assert str(exc.value) == line
    (copy / "00" / "poses" / "c" / "0" / "0" / "0").unlink()
    with pytest.raises(IntegrityError) as exc:
        PoseStore(copy).verify()
    assert str(exc.value) == (
        f"{copy}: the content fingerprint does not match sequence 00's digests and metadata arrays (chunk file "
        f"00/poses/c/0/0/0 does not exist); {REBUILD.format(store=copy)}"
    )


def test_a_missing_array_makes_the_sequence_damaged(store):
    (store / "00" / "points" / "zarr.json").unlink()
    line = (
        f"{store}: array points of sequence 00 cannot be opened (00/points/zarr.json does not exist); the sequence "
        f"is damaged, {REBUILD.format(store=store)}"
    )
    ps = PoseStore(store)
    for call in (lambda: ps.sequence("00"), ps.verify):
        with pytest.raises(IntegrityError) as exc:
            call()
        assert str(exc.value) == line
    row = ps.summary()["sequences"][0]
    assert (row["complete"], row["damaged"]) == (False, line)
    (store / "00" / "zarr.json").unlink()
    with pytest.raises(IntegrityError) as exc:
        ps.sequence("00")
    assert str(exc.value) == (
        f"{store}: sequence 00 cannot be opened (00/zarr.json does not exist); the sequence is damaged, "
        f"{REBUILD.format(store=store)}"
    )


def test_damage_errors_cross_process_boundaries_whole():
    """DataLoader workers send errors back pickled: the fields survive."""
    e = DamagedScanError("line", sequence="03", index=4, frame=4, chunk="03/points/c/1/0/0")
    back = pickle.loads(pickle.dumps(e))
    assert (str(back), back.sequence, back.index, back.frame, back.chunk) == ("line", "03", 4, 4, "03/points/c/1/0/0")
    assert isinstance(back, HaposeError)
