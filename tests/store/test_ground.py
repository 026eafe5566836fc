"""The removed ground kept for the refinement (store schema 3, ``ground.keep_points``): written
beside the points with normals of its own, digested and covered by the content fingerprint, read
back checked, left out of the network's points; a schema-2 store and ``keep_points: 0`` keep none."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest
import zarr

from hapose.errors import DamagedScanError, IntegrityError
from hapose.preprocess import PreprocessConfig, ScanResult, load_preprocess_config, preprocess_scan
from hapose.store import PoseStore, SequenceMeta, StoreWriter, write_shard
from hapose.store.schema import GROUND_ARRAYS, scan_digest, shard_bounds

F, P, G, S = 7, 16, 8, 3  # scans 3, 4, 5 share shard 1

REBUILD = (
    "rebuild it with 'hapose preprocess KITTI_ROOT {store} --sequences 00 --overwrite --config CONFIG', CONFIG "
    "holding the store's preprocess_config ('hapose inspect {store} --json' shows it)"
)


def config(keep: int = G) -> PreprocessConfig:
    return PreprocessConfig.model_validate(
        {"padding": {"max_points": P}, "ground": {"keep_points": keep}, "store": {"scans_per_shard": S}})


def meta() -> SequenceMeta:
    return SequenceMeta(name="00", frame_ids=np.arange(F) + 100, timestamps=np.arange(F) * 0.1,
                        T_cam0_velo=np.eye(4), poses_velo=np.tile(np.eye(4), (F, 1, 1)),
                        source_fingerprint="sha256:src")


def write(location: Path, keep: int = G, **writer) -> list[tuple[np.ndarray, np.ndarray]]:
    """F scans of 10 point rows and 5 + i ground rows; returns each scan's padded (points, ground)."""
    rng = np.random.default_rng(0)
    rows = []
    for i in range(F):
        pts, ground = np.zeros((P, 7), np.float32), np.zeros((G, 7), np.float32)
        pts[:10] = rng.normal(size=(10, 7))
        ground[: 5 + i % 4] = rng.normal(size=(5 + i % 4, 7))
        rows.append((pts, ground))
    with StoreWriter(location, config(keep), **writer) as w:
        for k in w.plan_sequence(meta()):
            results = [ScanResult(points=rows[i][0], num_points=10, ground_plane=np.array([0, 0, 1, 1.7]),
                                  ground_points=rows[i][1], ground_num_points=5 + i % 4)
                       for i in range(*shard_bounds(k, F, S))]
            write_shard(str(location), "00", k, S, F, results)
        w.finish_sequence("00")
    return rows


def advice(store: Path, check: bool = True) -> str:
    rebuild = REBUILD.format(store=store)
    return f"check the store with 'hapose inspect {store} --verify' and {rebuild}" if check else rebuild


def test_the_ground_is_written_digested_and_read_back(tmp_path):
    store = tmp_path / "s.zarr"
    rows = write(store)
    g = zarr.open_group(str(store), mode="r")["00"]
    assert g.attrs["max_ground_points"] == G
    assert (g["ground_points"].shape, g["ground_points"].chunks) == ((F, G, 7), (1, G, 7))
    assert g["ground_num_points"][:].tolist() == [5 + i % 4 for i in range(F)]
    for i, (_, ground) in enumerate(rows):
        assert bytes(g["ground_digests"][i]) == bytes(scan_digest(ground, 5 + i % 4))
    seq = PoseStore(store).sequence("00")
    assert seq.has_ground
    for i, (pts, ground) in enumerate(rows):
        np.testing.assert_array_equal(seq.ground(i), ground[: 5 + i % 4])
        np.testing.assert_array_equal(seq.scan(i), pts[:10])
    assert PoseStore(store).verify() == {"00": F}
    summary = PoseStore(store).summary()["sequences"][0]
    assert summary["max_ground_points"] == G and summary["mean_ground_points"] == pytest.approx(
        np.mean([5 + i % 4 for i in range(F)]))


def test_a_flipped_ground_byte_is_caught_on_read_and_by_verify(tmp_path):
    store = tmp_path / "s.zarr"
    write(store)
    shard = store / "00" / "ground_points" / "c" / "1" / "0" / "0"
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0xFF
    shard.write_bytes(bytes(data))
    seq = PoseStore(store).sequence("00")
    # the byte lands in scan 4's chunk of the shard (zstd keeps the other two decodable)
    assert seq.ground(3).shape == (8, 7) and seq.ground(5).shape == (6, 7)
    line = (f"{store}: the ground of scan 4 (frame 104) of sequence 00 does not match its digest (chunk "
            "00/ground_points/c/1/0/0 is damaged); {}")
    with pytest.raises(DamagedScanError) as exc:
        seq.ground(4)
    assert str(exc.value) == line.format(advice(store))
    np.testing.assert_array_equal(seq.scan(4).shape, (10, 7))  # the network's points are not touched
    with pytest.raises(DamagedScanError) as exc:
        PoseStore(store).verify()
    assert str(exc.value) == line.format(advice(store, check=False))


def test_a_deleted_ground_chunk_is_missing(tmp_path):
    store = tmp_path / "s.zarr"
    write(store)
    (store / "00" / "ground_points" / "c" / "1" / "0" / "0").unlink()
    with pytest.raises(DamagedScanError) as exc:
        PoseStore(store).sequence("00").ground(4)
    assert str(exc.value) == (
        f"{store}: the ground of scan 4 (frame 104) of sequence 00 is missing (chunk file "
        f"00/ground_points/c/1/0/0 does not exist); {advice(store)}"
    )


def test_the_content_fingerprint_covers_the_ground_digests(tmp_path):
    store = tmp_path / "s.zarr"
    write(store)
    root = zarr.open_group(str(store), mode="r+")
    d = root["00"]["ground_digests"]
    changed = np.asarray(d[:])
    changed[2, 0] ^= 0xFF
    d[:] = changed
    with pytest.raises(IntegrityError) as exc:
        PoseStore(store).sequence("00").ground(2)
    assert str(exc.value) == (
        f"{store}: the content fingerprint does not match sequence 00's digests and metadata arrays (one of "
        f"digests, poses, relative_poses, timestamps, frame_ids, T_cam0_velo, ground_digests changed); "
        f"{advice(store, check=False)}")


def test_a_store_without_ground(tmp_path, caplog):
    # keep_points 0: schema 3 without the arrays; a schema-2 store: none, whatever the config
    for keep, schema in ((0, 3), (G, 2)):
        store = tmp_path / f"s{keep}-{schema}.zarr"
        rows = write(store, keep=keep, schema_version=schema)
        g = zarr.open_group(str(store), mode="r")["00"]
        assert not any(a in g for a in GROUND_ARRAYS), (keep, schema)
        seq = PoseStore(store).sequence("00")
        assert not seq.has_ground and seq.ground(1).shape == (0, 7)
        np.testing.assert_array_equal(seq.scan(1), rows[1][0][:10])
        assert PoseStore(store).verify() == {"00": F}
    from hapose.pipelines.predict.run import warn_no_ground

    with caplog.at_level(logging.WARNING, logger="hapose.pipelines.predict"):
        warn_no_ground(PoseStore(tmp_path / f"s{G}-2.zarr").sequence("00"))
        warn_no_ground(PoseStore(tmp_path / "s0-3.zarr").sequence("00"))
    assert caplog.messages == [
        f"sequence 00 in {tmp_path / f's{G}-2.zarr'} keeps no ground points (store schema 2, an older hapose's): "
        "--refine icp registers its scans without their ground, which leaves height, roll and pitch less "
        "constrained; preprocess it again with the default preset to keep them",
        f"sequence 00 in {tmp_path / 's0-3.zarr'} keeps no ground points (preprocessed with ground.keep_points 0): "
        "--refine icp registers its scans without their ground, which leaves height, roll and pitch less "
        "constrained; preprocess it again with the default preset to keep them",
    ]


@pytest.mark.kitti
def test_the_sample_keeps_its_whole_ground_and_the_same_points(kitti_sample):
    """On real scans at the default preset: the ground kept is every point ground removal took
    (below keep_points) or a subsample of them, on the stored plane, with upright normals; the
    points the network reads are those of a config that keeps no ground, bit for bit."""
    from hapose.datasets.kitti import open_kitti

    fast = load_preprocess_config("fast")
    none = fast.model_copy(update={"ground": fast.ground.model_copy(update={"keep_points": 0})})
    seq = open_kitti(kitti_sample, ["07"])[0]
    for i in range(0, 10, 3):
        raw = seq.load_scan(i)
        r, r0 = preprocess_scan(raw, i, fast), preprocess_scan(raw, i, none)
        assert r0.ground_points is None and r0.ground_num_points == 0
        np.testing.assert_array_equal(r.points, r0.points)
        removed = r.counts["voxel"] - r.counts["ground"]
        assert r.ground_num_points == min(removed, fast.ground.keep_points) and r.ground_num_points > 2000
        ground = r.ground_points[: r.ground_num_points]
        assert not r.ground_points[r.ground_num_points:].any()
        plane = r.ground_plane
        assert np.abs(ground[:, :3] @ plane[:3] + plane[3]).max() < fast.ground.distance_threshold
        # normals of a flat road: upright, and turned towards the sensor above it
        up = ground[:, 3:6] @ plane[:3]
        assert np.median(up) > 0.99 and (up > 0.9).mean() > 0.85
        np.testing.assert_array_equal(ground[:, 6], ground[:, 6].clip(0, 1))  # reflectance kept
