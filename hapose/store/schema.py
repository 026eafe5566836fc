"""The hapose store schema (zarr v3), version 3. ``docs/store.md`` documents it for readers
that do not use hapose.

Layout::

    STORE/                     group; attributes: see ROOT_ATTRS below
      XX/                      one group per sequence
        points          (F, P_max, C) float32  chunk (1, P_max, C), shard (S, P_max, C)
        num_points      (F,)          int32    valid rows of points[i]
        scan_ok         (F,)          bool     False for a scan skipped as bad
        ground_plane    (F, 4)        float32  removed plane a b c d, NaN where none
        checksums       (F, 32)       uint8    sha256 of points[i] bytes + num_points[i]
        digests         (F, 8)        uint8    xxh3_64 of the same bytes (schema 2; absent in 1)
        ground_points   (F, G_max, C) float32  the removed ground, for the refinement (schema 3,
                                               where ground.keep_points > 0; chunked as points)
        ground_num_points (F,)        int32    valid rows of ground_points[i]
        ground_digests  (F, 8)        uint8    xxh3_64 of ground_points[i] bytes + ground_num_points[i]
        shard_done      (n_shards,)   uint8    1 once shard k is fully written
        poses           (F, 4, 4)     float64  GT T_velo0_veloi (absent without GT)
        relative_poses  (F-1, 4, 4)   float64  GT T_veloi_velo(i+1) (absent without GT)
        timestamps      (F,)          float64  seconds
        frame_ids       (F,)          int64    frame numbers of the source scans
        T_cam0_velo     (4, 4)        float64  LiDAR -> camera 0 extrinsic

Schema 3 is schema 2 with the optional ``ground_*`` arrays, whose digests its content fingerprint
covers too (so a hapose that reads schema 2 would find the fingerprint changed). Schema 1 (hapose
before the ``digests`` array) is the same without ``digests``; its content fingerprint covers the
checksums and the metadata arrays, schema 2's (and 3's) the digests and the metadata arrays, its
checksums recorded under a fingerprint of their own. hapose reads all three, checks a scan read
against its digest where the store has one (xxh3_64; what each check costs is measured in
experiments/2026-12-17-fast-digests) and against its sha256 otherwise, and checks both in
:meth:`hapose.store.PoseStore.verify`.
"""

from __future__ import annotations

import hashlib

import numpy as np
import xxhash

#: The schema a new store is written in.
SCHEMA_VERSION = 3
#: The schemas this hapose reads (and extends: a store is written on in its own schema).
READ_SCHEMAS = (1, 2, 3)
FORMAT_NAME = "hapose-store"

PER_SCAN_ARRAYS = ("points", "num_points", "scan_ok", "ground_plane", "checksums", "digests")
META_ARRAYS = ("poses", "relative_poses", "timestamps", "frame_ids", "T_cam0_velo")
#: The removed ground kept for the refinement (schema 3, where the config keeps it).
GROUND_ARRAYS = ("ground_points", "ground_num_points", "ground_digests")


def keeps_ground(schema_version: int, config) -> bool:
    """Whether a sequence written in ``schema_version`` with preprocessing ``config`` holds the
    :data:`GROUND_ARRAYS` (schema 3, ground removal on, ``ground.keep_points`` above 0)."""
    return schema_version >= 3 and config.ground.enabled and config.ground.keep_points > 0


def per_scan_arrays(schema_version: int) -> tuple[str, ...]:
    """The per-scan arrays of a store of ``schema_version``: schema 1 has no ``digests``."""
    return PER_SCAN_ARRAYS if schema_version >= 2 else tuple(a for a in PER_SCAN_ARRAYS if a != "digests")


def num_shards(num_scans: int, scans_per_shard: int) -> int:
    """How many shards hold ``num_scans`` scans."""
    return -(-num_scans // scans_per_shard)


def shard_bounds(shard: int, num_scans: int, scans_per_shard: int) -> tuple[int, int]:
    """The scan range ``[start, stop)`` of one shard."""
    start = shard * scans_per_shard
    return start, min(start + scans_per_shard, num_scans)


def scan_checksum(points: np.ndarray, num_points: int) -> np.ndarray:
    """sha256 of one stored scan: its padded rows as little-endian float32 and its valid count.

    Returns:
        ``(32,)`` uint8 digest.
    """
    h = hashlib.sha256(np.ascontiguousarray(points, dtype="<f4").data)  # hashed in place, not copied to bytes
    h.update(np.int32(num_points).astype("<i4").tobytes())
    return np.frombuffer(h.digest(), dtype=np.uint8).copy()


def scan_digest(points: np.ndarray, num_points: int) -> np.ndarray:
    """xxh3_64 (seed 0) of the bytes :func:`scan_checksum` hashes: the fast check of a scan read.

    Returns:
        ``(8,)`` uint8 digest, in xxhash's canonical (big-endian) byte order: ``digest()``.
    """
    h = xxhash.xxh3_64(np.ascontiguousarray(points, dtype="<f4").data)
    h.update(np.int32(num_points).astype("<i4").tobytes())
    return np.frombuffer(h.digest(), dtype=np.uint8).copy()


def read_hashes(schema_version: int) -> str:
    """The per-scan array a read checks a scan against, which the content fingerprint covers:
    ``digests`` from schema 2, ``checksums`` in schema 1."""
    return "digests" if schema_version >= 2 else "checksums"


def content_fingerprint(scan_hashes: np.ndarray, meta: dict[str, np.ndarray], *, schema_version: int) -> str:
    """The identity of a stored sequence: the per-scan hashes a read checks (:func:`read_hashes`)
    and its metadata arrays. It is what every reader checks first, so it covers what a read needs
    and no more: from schema 2 the digests, not the checksums (:func:`checksums_fingerprint`), which
    only ``verify`` reads; the first read of a sequence then reads as many chunks as in schema 1.

    Args:
        scan_hashes: schemas 2 and 3: ``(F, 8)`` uint8 per-scan xxh3_64 digests; schema 1: ``(F, 32)``
            uint8 sha256 checksums (the fingerprint an older hapose recorded).
        meta: the arrays of :data:`META_ARRAYS` that exist, by name, and in schema 3 the
            ``ground_digests`` where the sequence keeps its ground.
        schema_version: the store's.
    """
    data = np.ascontiguousarray(scan_hashes, dtype=np.uint8).tobytes()
    h = hashlib.sha256(b"digests" + data) if schema_version >= 2 else hashlib.sha256(data)
    if schema_version >= 3 and "ground_digests" in meta:
        h.update(b"ground_digests" + np.ascontiguousarray(meta["ground_digests"], dtype=np.uint8).tobytes())
    for name in META_ARRAYS:
        if name in meta:
            arr = np.asarray(meta[name])
            h.update(name.encode())
            h.update(np.ascontiguousarray(arr, dtype=arr.dtype.newbyteorder("<")).tobytes())
    return "sha256:" + h.hexdigest()


def checksums_fingerprint(checksums: np.ndarray) -> str:
    """sha256 of a schema-2 sequence's ``(F, 32)`` checksums array, recorded beside its content
    fingerprint (which covers its digests instead)."""
    return "sha256:" + hashlib.sha256(np.ascontiguousarray(checksums, dtype=np.uint8).tobytes()).hexdigest()
