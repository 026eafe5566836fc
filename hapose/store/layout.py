"""A new sequence's group: what the store records of a source sequence, and the arrays (shapes,
chunks, shards, codecs) its scans are written into."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from hapose.preprocess.config import PreprocessConfig
from hapose.preprocess.steps import CHANNELS
from hapose.store.nodes import child_array
from hapose.store.schema import keeps_ground, num_shards

if TYPE_CHECKING:
    import zarr


@dataclass(frozen=True)
class SequenceMeta:
    """What the store records of a source sequence before any scan is processed.

    Attributes:
        name: sequence name (``"00"``).
        frame_ids: ``(F,)`` int64 source frame numbers.
        timestamps: ``(F,)`` float64 seconds.
        T_cam0_velo: ``(4, 4)`` LiDAR -> camera 0.
        poses_velo: ``(F, 4, 4)`` GT ``T_velo0_veloi`` or ``None``.
        source_fingerprint: identity of the source files.
        missing: 0-based indices of scans skipped as bad.
        missing_reasons: index -> why, for the ``missing`` scans (one line naming the file).
        source: where the sequence comes from (``"kitti-odometry"``, ``"point-cloud-folder"``,
            ``"rosbag"``).
        assumed: what was assumed for lack of a source file (``T_cam0_velo``, ``timestamps``) -> how.
        kitti_vertical_angle: whether KITTI's vertical-angle fix was applied to its scans (the
            config's, for KITTI's own data only).
    """

    name: str
    frame_ids: np.ndarray
    timestamps: np.ndarray
    T_cam0_velo: np.ndarray
    poses_velo: np.ndarray | None
    source_fingerprint: str
    missing: tuple[int, ...] = field(default_factory=tuple)
    missing_reasons: dict[int, str] = field(default_factory=dict)
    source: str = "kitti-odometry"
    assumed: dict[str, str] = field(default_factory=dict)
    kitti_vertical_angle: bool | None = None

    @property
    def num_scans(self) -> int:
        return len(self.frame_ids)


def compressors(config: PreprocessConfig) -> list[Any]:
    """The zarr codecs of the config's ``store`` section (every array of a sequence uses them)."""
    from zarr.codecs import BloscCodec, ZstdCodec

    layout = config.store
    if layout.codec == "zstd":
        return [ZstdCodec(level=layout.level)]
    cname: Literal["zstd", "lz4"] = "zstd" if layout.codec == "blosc-zstd" else "lz4"
    return [BloscCodec(cname=cname, clevel=min(layout.level, 9), shuffle="shuffle")]


def create_arrays(g: zarr.Group, meta: SequenceMeta, config: PreprocessConfig, schema_version: int) -> None:
    """Give a new, empty sequence group ``g`` its attributes and every array of ``schema_version``:
    the per-scan arrays chunked on the shards' boundaries (empty until the shard tasks write
    them), and the metadata arrays written whole from ``meta``."""
    from hapose.geometry import consecutive_relative

    F = meta.num_scans
    P = config.padding.max_points
    C = len(CHANNELS)
    S = config.store.scans_per_shard
    G = config.ground.keep_points if keeps_ground(schema_version, config) else 0
    g.attrs.update(
        {"channels": list(CHANNELS), "num_scans": F, "max_points": P, "scans_per_shard": S,
         **({"max_ground_points": G} if schema_version >= 3 else {})}
    )
    comp = compressors(config)
    rows = {"points": P, **({"ground_points": G} if G else {})}
    for array, n in rows.items():
        g.create_array(
            array,
            shape=(F, n, C),
            chunks=(1, n, C),
            shards=(S, n, C),
            dtype="float32",
            compressors=comp,
            fill_value=0.0,
            dimension_names=("scan", "point", "channel"),
        )
        child_array(g, array).attrs.update({"channels": list(CHANNELS), "frame": "velo_i"})
    per_scan: dict[str, tuple[str, tuple[int, ...], Any]] = {
        "num_points": ("int32", (), 0),
        "scan_ok": ("bool", (), False),
        "ground_plane": ("float32", (4,), np.nan),
        "checksums": ("uint8", (32,), 0),
    }
    if schema_version >= 2:
        per_scan["digests"] = ("uint8", (8,), 0)
    if G:
        per_scan["ground_num_points"] = ("int32", (), 0)
        per_scan["ground_digests"] = ("uint8", (8,), 0)
    for name, (dtype, tail, fill) in per_scan.items():
        g.create_array(
            name, shape=(F, *tail), chunks=(S, *tail), dtype=dtype, compressors=comp, fill_value=fill
        )
    g.create_array("shard_done", shape=(num_shards(F, S),), chunks=(1,), dtype="uint8", fill_value=0)

    def put(name: str, data: np.ndarray) -> None:
        g.create_array(name, data=np.ascontiguousarray(data), compressors=comp)

    put("timestamps", meta.timestamps.astype(np.float64))
    put("frame_ids", meta.frame_ids.astype(np.int64))
    put("T_cam0_velo", meta.T_cam0_velo.astype(np.float64))
    if meta.poses_velo is not None:
        put("poses", meta.poses_velo.astype(np.float64))
        put("relative_poses", consecutive_relative(meta.poses_velo))
        child_array(g, "poses").attrs.update({"frame": "T_velo0_veloi: scan i in the first scan's LiDAR frame"})
        child_array(g, "relative_poses").attrs.update(
            {"frame": "T_veloi_velo(i+1): scan i+1 in scan i's LiDAR frame"})
