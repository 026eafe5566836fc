"""Per-scan digests (store schema 2): written beside the sha256 checksums and covered by the content
fingerprint; a read checks the digest, ``verify`` both and names the one that fails. A schema-1
store (an older hapose's, no digests) is read with sha256, verified, and written on in schema 1."""

from __future__ import annotations

import hashlib
import logging
from pathlib import Path

import numpy as np
import pytest
import zarr

import hapose.store.sequence as sequence
from hapose.errors import DamagedScanError, IntegrityError
from hapose.preprocess import PreprocessConfig, ScanResult
from hapose.store import PoseStore, SequenceMeta, StoreWriter, write_shard
from hapose.store.schema import (
    META_ARRAYS,
    checksums_fingerprint,
    content_fingerprint,
    scan_checksum,
    scan_digest,
    shard_bounds,
)

F, P, S = 7, 16, 3  # scans 3, 4, 5 share shard 1: 00/points/c/1/0/0, 00/digests/c/1/0

#: What the errors say to do, for a store of a config that is no preset.
REBUILD = (
    "rebuild it with 'hapose preprocess KITTI_ROOT {store} --sequences {seq} --overwrite --config CONFIG', CONFIG "
    "holding the store's preprocess_config ('hapose inspect {store} --json' shows it)"
)


def advice(store: Path, check: bool = True, seq: str = "00") -> str:
    rebuild = REBUILD.format(store=store, seq=seq)
    return f"check the store with 'hapose inspect {store} --verify' and {rebuild}" if check else rebuild


def config() -> PreprocessConfig:
    return PreprocessConfig.model_validate({"padding": {"max_points": P}, "store": {"scans_per_shard": S}})


def meta(name: str = "00") -> SequenceMeta:
    poses = np.tile(np.eye(4), (F, 1, 1))
    poses[:, 0, 3] = np.arange(F) * 0.8
    return SequenceMeta(name=name, frame_ids=np.arange(F) + 100, timestamps=np.arange(F) * 0.1,
                        T_cam0_velo=np.eye(4), poses_velo=poses, source_fingerprint="sha256:src")


def rows_of(seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    rows = [np.zeros((P, 7), np.float32) for _ in range(F)]
    for row in rows:
        row[:10] = rng.normal(size=(10, 7))
    return rows


def write(location: Path, name: str = "00", seed: int = 0, shards=None, **writer) -> list[np.ndarray]:
    """Sequence ``name`` of F scans of 10 valid rows (frames 100-106), all its shards or
    ``shards`` (then left unfinished); returns the padded rows."""
    rows = rows_of(seed)
    with StoreWriter(location, config(), **writer) as w:
        for k in w.plan_sequence(meta(name)):
            if shards is not None and k not in shards:
                continue
            results = [ScanResult(points=rows[i], num_points=10, ground_plane=np.array([0, 0, 1, 1.7]))
                       for i in range(*shard_bounds(k, F, S))]
            write_shard(str(location), name, k, S, F, results)
        if shards is None:
            w.finish_sequence(name)
    return rows


def refingerprint(store: Path, name: str = "00") -> None:
    """Record the fingerprints of a schema-2 sequence's arrays as they are now (as if the values
    had been written so by the writer)."""
    root = zarr.open_group(str(store), mode="r+")
    g = root[name]
    fp = content_fingerprint(g["digests"][:], {k: g[k][:] for k in META_ARRAYS if k in g}, schema_version=2)
    seqs = dict(root.attrs["sequences"])
    seqs[name] = {**seqs[name], "content_fingerprint": fp, "checksums_fingerprint": checksums_fingerprint(
        g["checksums"][:])}
    root.attrs.update({"sequences": seqs})


def fingerprint_of(g, first: bytes) -> str:
    """The content fingerprint's recipe (docs/store.md): sha256 of ``first``, then each metadata
    array's name and bytes."""
    h = hashlib.sha256(first)
    for k in META_ARRAYS:
        h.update(k.encode())
        h.update(np.ascontiguousarray(g[k][:]).tobytes())
    return "sha256:" + h.hexdigest()


def flip_byte(path: Path, offset: int) -> None:
    data = bytearray(path.read_bytes())
    data[offset] ^= 0xFF
    path.write_bytes(bytes(data))


@pytest.fixture
def no_sha256_on_read(monkeypatch):
    """Reads must not compute a scan's sha256 in a schema-2 store: it raises if they do."""
    def refuse(points, num_points):
        raise AssertionError("a read computed a sha256")

    monkeypatch.setitem(sequence.SCAN_CHECKS, "checksums", (refuse, sequence.SCAN_CHECKS["checksums"][1]))


# --- schema 2 -------------------------------------------------------------------------------------


def test_digests_are_written_beside_the_checksums_and_fingerprinted(tmp_path):
    store = tmp_path / "s.zarr"
    rows = write(store)
    root = zarr.open_group(str(store), mode="r")
    assert root.attrs["hapose"]["schema_version"] == 3  # schema 2's digests; no ground kept (keep_points 0)
    g = root["00"]
    assert not any(a in g for a in ("ground_points", "ground_num_points", "ground_digests"))
    assert (g["digests"].shape, g["digests"].dtype, g["digests"].chunks) == ((F, 8), np.uint8, (S, 8))
    assert g["checksums"].chunks == (S, 32)
    import xxhash

    for i, row in enumerate(rows):
        # xxh3_64 of the bytes the sha256 covers: the row as little-endian float32, then the count
        data = row.astype("<f4").tobytes() + np.int32(10).astype("<i4").tobytes()
        assert bytes(g["digests"][i]) == xxhash.xxh3_64(data).digest() == bytes(scan_digest(row, 10))
        assert bytes(g["checksums"][i]) == hashlib.sha256(data).digest()
    entry = root.attrs["sequences"]["00"]
    # the content fingerprint covers what a read checks, the digests; the checksums have their own
    assert entry["content_fingerprint"] == fingerprint_of(g, b"digests" + bytes(g["digests"][:]))
    assert entry["checksums_fingerprint"] == "sha256:" + hashlib.sha256(bytes(g["checksums"][:])).hexdigest()
    assert PoseStore(store).verify() == {"00": F}


def test_a_flipped_byte_is_caught_by_the_digest_on_read(tmp_path, no_sha256_on_read):
    store = tmp_path / "s.zarr"
    rows = write(store)
    flip_byte(store / "00" / "points" / "c" / "1" / "0" / "0", 200)  # scan 3's compressed rows: other numbers
    seq = PoseStore(store).sequence("00")
    np.testing.assert_array_equal(seq.scan(4), rows[4][:10])
    with pytest.raises(DamagedScanError) as exc:
        seq.scan(3)
    assert str(exc.value) == (
        f"{store}: scan 3 (frame 103) of sequence 00 does not match its checksum (chunk 00/points/c/1/0/0 is "
        f"damaged); {advice(store)}"
    )


def test_a_deleted_chunk_is_missing_whichever_check_reads_it(tmp_path, no_sha256_on_read):
    store = tmp_path / "s.zarr"
    write(store)
    (store / "00" / "points" / "c" / "1" / "0" / "0").unlink()
    (store / "00" / "num_points" / "c" / "2").unlink()
    seq = PoseStore(store).sequence("00")
    with pytest.raises(DamagedScanError) as exc:
        seq.scan(4)
    assert str(exc.value) == (
        f"{store}: scan 4 (frame 104) of sequence 00 is missing (chunk file 00/points/c/1/0/0 does not exist); "
        f"{advice(store)}"
    )
    with pytest.raises(DamagedScanError) as exc:
        seq.scan(6)
    assert str(exc.value) == (
        f"{store}: scan 6 (frame 106) of sequence 00 is missing (chunk file 00/num_points/c/2 does not exist); "
        f"{advice(store)}"
    )


def test_a_damaged_digests_chunk_fails_the_sequence(tmp_path):
    store = tmp_path / "s.zarr"
    write(store)
    zarr.open_group(str(store), mode="r+")["00"]["digests"][4] = 0
    line = (
        f"{store}: the content fingerprint does not match sequence 00's digests and metadata arrays (one of "
        f"digests, poses, relative_poses, timestamps, frame_ids, T_cam0_velo changed); {advice(store, check=False)}"
    )
    for call in (lambda: PoseStore(store).sequence("00").scan(0), PoseStore(store).verify):
        with pytest.raises(IntegrityError) as exc:
            call()
        assert str(exc.value) == line
    (store / "00" / "digests" / "c" / "1" / "0").unlink()
    with pytest.raises(IntegrityError) as exc:
        PoseStore(store).sequence("00").scan(0)
    assert str(exc.value) == (
        f"{store}: the content fingerprint does not match sequence 00's digests and metadata arrays (chunk file "
        f"00/digests/c/1/0 does not exist); {advice(store, check=False)}"
    )


def test_damaged_checksums_fail_verify_not_reads(tmp_path, no_sha256_on_read):
    store = tmp_path / "s.zarr"
    rows = write(store)
    zarr.open_group(str(store), mode="r+")["00"]["checksums"][4] = 0
    seq = PoseStore(store).sequence("00")
    np.testing.assert_array_equal(seq.scan(4), rows[4][:10])  # a read checks the digest alone
    with pytest.raises(IntegrityError) as exc:
        PoseStore(store).verify()
    assert str(exc.value) == (
        f"{store}: the checksums fingerprint does not match sequence 00's checksums (they changed); "
        f"{advice(store, check=False)}"
    )
    (store / "00" / "checksums" / "c" / "2" / "0").unlink()
    with pytest.raises(IntegrityError) as exc:
        PoseStore(store).verify()
    assert str(exc.value) == (
        f"{store}: the checksums fingerprint does not match sequence 00's checksums (chunk file "
        f"00/checksums/c/2/0 does not exist); {advice(store, check=False)}"
    )


def test_verify_names_the_check_that_fails(tmp_path):
    store = tmp_path / "s.zarr"
    write(store)
    g = zarr.open_group(str(store), mode="r+")["00"]
    g["digests"][4] = 7  # a digest not of the bytes written, recorded as if it were
    refingerprint(store)
    with pytest.raises(DamagedScanError) as exc:
        PoseStore(store).sequence("00").scan(4)  # a read has only the digest to go by
    assert str(exc.value) == (
        f"{store}: scan 4 (frame 104) of sequence 00 does not match its checksum (chunk 00/points/c/1/0/0 is "
        f"damaged); {advice(store)}"
    )
    with pytest.raises(DamagedScanError) as exc:
        PoseStore(store).verify()
    assert str(exc.value) == (
        f"{store}: scan 4 (frame 104) of sequence 00 does not match its xxh3_64 digest (its sha256 checksum "
        f"matches; chunk 00/points/c/1/0/0 or its digest in 00/digests/c/1/0 is damaged); {advice(store, check=False)}"
    )
    g["digests"][4] = scan_digest(g["points"][4], 10)  # intact again
    g["checksums"][1] = 0  # now the sha256 of scan 1 is the wrong one
    refingerprint(store)
    PoseStore(store).sequence("00").scan(1)  # its digest matches: a read does not notice
    with pytest.raises(DamagedScanError) as exc:
        PoseStore(store).verify()
    assert str(exc.value) == (
        f"{store}: scan 1 (frame 101) of sequence 00 does not match its sha256 checksum (its xxh3_64 digest "
        f"matches; chunk 00/points/c/0/0/0 or its checksum in 00/checksums/c/0/0 is damaged); "
        f"{advice(store, check=False)}"
    )
    g["points"][6, 0, 0] += 1.0  # changed bytes: neither matches, the line of a read
    g["checksums"][1] = scan_checksum(g["points"][1], 10)
    refingerprint(store)
    with pytest.raises(DamagedScanError) as exc:
        PoseStore(store).verify()
    assert str(exc.value) == (
        f"{store}: scan 6 (frame 106) of sequence 00 does not match its checksum (chunk 00/points/c/2/0/0 is "
        f"damaged); {advice(store, check=False)}"
    )


# --- schema 1 -------------------------------------------------------------------------------------


def test_a_schema_1_store_reads_and_verifies_with_sha256(tmp_path):
    store = tmp_path / "s.zarr"
    rows = write(store, schema_version=1)
    root = zarr.open_group(str(store), mode="r")
    assert root.attrs["hapose"]["schema_version"] == 1 and "digests" not in root["00"]
    g = root["00"]
    # the fingerprint an older hapose records: of the checksums and the metadata arrays
    assert root.attrs["sequences"]["00"]["content_fingerprint"] == fingerprint_of(g, bytes(g["checksums"][:]))
    assert "checksums_fingerprint" not in root.attrs["sequences"]["00"]
    ps = PoseStore(store)
    assert ps.summary()["schema_version"] == 1
    seq = ps.sequence("00")
    assert seq.read_checks == seq.scan_checks == ("checksums",)
    for i, row in enumerate(rows):
        np.testing.assert_array_equal(seq.scan(i), row[:10])
    assert ps.verify() == {"00": F}
    flip_byte(store / "00" / "points" / "c" / "1" / "0" / "0", 200)
    with pytest.raises(DamagedScanError) as exc:
        PoseStore(store).sequence("00").scan(3)
    assert str(exc.value) == (
        f"{store}: scan 3 (frame 103) of sequence 00 does not match its checksum (chunk 00/points/c/1/0/0 is "
        f"damaged); {advice(store)}"
    )


def test_a_schema_1_store_is_written_on_in_schema_1(tmp_path, caplog):
    store = tmp_path / "s.zarr"
    write(store, name="00", schema_version=1, shards=[1])  # interrupted after one shard
    with caplog.at_level(logging.WARNING, logger="hapose.store.writer"):
        rows = write(store, name="00")  # resumed by this hapose
    assert caplog.messages == [
        f"{store} has store schema 1 (an older hapose's, without per-scan digests: its scans are checked with "
        "sha256 on read, slower for large padding.max_points, and it keeps no ground for --refine icp): it is "
        "written on in schema 1; preprocess into a new store for schema 3"
    ]
    write(store, name="01", seed=1)  # a sequence added
    write(store, name="00", overwrite=True)  # one sequence rebuilt, as the damage lines advise: the other kept
    root = zarr.open_group(str(store), mode="r")
    assert root.attrs["hapose"]["schema_version"] == 1
    assert "digests" not in root["00"] and "digests" not in root["01"]
    ps = PoseStore(store)
    assert ps.complete_sequences == ["00", "01"] and ps.verify() == {"00": F, "01": F}
    np.testing.assert_array_equal(ps.sequence("00").scan(5), rows[5][:10])
    # a store of another config is replaced whole, in this hapose's schema
    StoreWriter(store, PreprocessConfig.model_validate({"padding": {"max_points": 32}}), overwrite=True).close()
    assert zarr.open_group(str(store), mode="r").attrs["hapose"]["schema_version"] == 3


def test_a_schema_1_store_publishes_as_schema_1(tmp_path):
    from hapose.store.publish import publish_store

    store = tmp_path / "s.zarr"
    write(store, schema_version=1)
    report = publish_store(store, tmp_path / "copy.zip")
    copy = PoseStore(tmp_path / "copy.zip")
    assert (report.scans_verified, copy.schema_version, copy.fingerprint) == (F, 1, PoseStore(store).fingerprint)
