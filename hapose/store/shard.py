"""The dask task of a write: one whole shard of a sequence, then its ``shard_done`` flag.

zarr v3 rewrites a whole shard on every write into it, so two writers touching one shard silently
lose each other's chunks: exactly one task writes each shard, covering it whole, and the small
per-scan arrays are chunked on the same boundaries. A task sets its flag last, so an interrupted
run resumes from the shards that were not finished, and a task run again (its dask worker lost)
writes nothing into a shard already flagged done.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hapose.errors import StoreError
from hapose.preprocess.scan import ScanResult
from hapose.store.location import open_zarr_store
from hapose.store.nodes import child_array, child_group, node_attrs
from hapose.store.schema import scan_checksum, scan_digest, shard_bounds


def write_shard(
    location: str,
    name: str,
    shard: int,
    scans_per_shard: int,
    num_scans: int,
    results: list[ScanResult | None],
    storage_options: dict[str, Any] | None = None,
) -> int:
    """Write one whole shard of a sequence, then flag it done. Runs on any dask worker.

    Args:
        location: the store path or URL.
        name: sequence name.
        shard: shard index.
        scans_per_shard: S of the store layout.
        num_scans: F of the sequence.
        results: one result per scan of the shard, ``None`` for a scan skipped as bad.
        storage_options: the filesystem's options for a URL (endpoint, credentials).

    Returns:
        The number of scans written: 0 when the shard is already flagged done, which is left as it
        is. Dask runs a finished task again when its worker is lost while a client still holds its
        result; the shard then written must not be written again, perhaps after the run has ended.
    """
    import zarr

    start, stop = shard_bounds(shard, num_scans, scans_per_shard)
    if len(results) != stop - start:
        raise StoreError(f"shard {shard} of sequence {name} needs {stop - start} scans, got {len(results)}")
    store = open_zarr_store(location, storage_options=storage_options)
    root = zarr.open_group(store, mode="r+", zarr_format=3, use_consolidated=False)
    g = child_group(root, name)

    def array(key: str) -> zarr.Array:
        return child_array(g, key)

    if array("shard_done")[shard]:
        return 0
    # the store's schema, not the array's presence: a schema-2 store missing its digests array fails here
    with_digests = node_attrs(root)["hapose"]["schema_version"] >= 2
    G = int(node_attrs(g).get("max_ground_points", 0))  # likewise: the sequence's layout, not what is there
    P, C = array("points").shape[1:]
    points = np.zeros((stop - start, P, C), dtype=np.float32)
    counts = np.zeros(stop - start, dtype=np.int32)
    ok = np.zeros(stop - start, dtype=bool)
    planes = np.full((stop - start, 4), np.nan, dtype=np.float32)
    for j, r in enumerate(results):
        if r is None:
            continue
        points[j] = r.points
        counts[j] = r.num_points
        ok[j] = True
        planes[j] = r.ground_plane
    checksums = np.stack([scan_checksum(points[j], counts[j]) for j in range(stop - start)])
    array("points")[start:stop] = points
    array("num_points")[start:stop] = counts
    array("scan_ok")[start:stop] = ok
    array("ground_plane")[start:stop] = planes
    array("checksums")[start:stop] = checksums
    if with_digests:
        # chunked like checksums, one chunk a shard: written whole by this task alone
        array("digests")[start:stop] = np.stack([scan_digest(points[j], counts[j]) for j in range(stop - start)])
    if G:
        ground = np.zeros((stop - start, G, C), dtype=np.float32)
        ground_counts = np.zeros(stop - start, dtype=np.int32)
        for j, r in enumerate(results):
            if r is not None:
                if r.ground_points is None or r.ground_points.shape != (G, C):
                    raise StoreError(f"shard {shard} of sequence {name}: scan {start + j} has no ground rows "
                                     f"of shape ({G}, {C}) for the store's ground.keep_points")
                ground[j], ground_counts[j] = r.ground_points, r.ground_num_points
        array("ground_points")[start:stop] = ground
        array("ground_num_points")[start:stop] = ground_counts
        array("ground_digests")[start:stop] = np.stack(
            [scan_digest(ground[j], ground_counts[j]) for j in range(stop - start)])
    array("shard_done")[shard] = 1
    return stop - start
