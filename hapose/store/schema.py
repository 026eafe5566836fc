"""The hapose store schema (zarr v3), version 1. ``docs/store.md`` documents it for readers
that do not use hapose.

Layout::

    STORE/                     group; attributes: see ROOT_ATTRS below
      XX/                      one group per sequence
        points          (F, P_max, C) float32  chunk (1, P_max, C), shard (S, P_max, C)
        num_points      (F,)          int32    valid rows of points[i]
        scan_ok         (F,)          bool     False for a scan skipped as bad
        ground_plane    (F, 4)        float32  removed plane a b c d, NaN where none
        checksums       (F, 32)       uint8    sha256 of points[i] bytes + num_points[i]
        shard_done      (n_shards,)   uint8    1 once shard k is fully written
        poses           (F, 4, 4)     float64  GT T_velo0_veloi (absent without GT)
        relative_poses  (F-1, 4, 4)   float64  GT T_veloi_velo(i+1) (absent without GT)
        timestamps      (F,)          float64  seconds
        frame_ids       (F,)          int64    frame numbers of the source scans
        T_cam0_velo     (4, 4)        float64  LiDAR -> camera 0 extrinsic
"""

from __future__ import annotations

import hashlib

import numpy as np

SCHEMA_VERSION = 1
FORMAT_NAME = "hapose-store"

PER_SCAN_ARRAYS = ("points", "num_points", "scan_ok", "ground_plane", "checksums")
META_ARRAYS = ("poses", "relative_poses", "timestamps", "frame_ids", "T_cam0_velo")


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
    h = hashlib.sha256(np.ascontiguousarray(points, dtype="<f4"))  # hashed in place, not copied to bytes
    h.update(np.int32(num_points).astype("<i4").tobytes())
    return np.frombuffer(h.digest(), dtype=np.uint8).copy()


def content_fingerprint(checksums: np.ndarray, meta: dict[str, np.ndarray]) -> str:
    """The identity of a stored sequence: its scan checksums and its metadata arrays.

    Args:
        checksums: ``(F, 32)`` uint8 per-scan digests.
        meta: the arrays of :data:`META_ARRAYS` that exist, by name.
    """
    h = hashlib.sha256(np.ascontiguousarray(checksums, dtype=np.uint8).tobytes())
    for name in META_ARRAYS:
        if name in meta:
            arr = np.asarray(meta[name])
            h.update(name.encode())
            h.update(np.ascontiguousarray(arr, dtype=arr.dtype.newbyteorder("<")).tobytes())
    return "sha256:" + h.hexdigest()
