"""Write a simulated KITTI drive as a folder of point clouds or a ROS bag.

:func:`hapose.datasets.sim.simulate_sequence` writes the KITTI odometry layout; these writers give
the same scans in the other formats :func:`hapose.datasets.open_drive` reads (``docs/drives.md``),
so the readers of those formats, and the pipelines behind them, can be run on a drive whose ground
truth is known. Any KITTI root works as the source, a simulated one or the real sample.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from hapose.datasets.kitti import open_kitti, read_pose_rows
from hapose.datasets.sim.sensor import o3d_tensor
from hapose.errors import ConfigError, MissingDependencyError, OutputError

#: The bag formats :func:`write_bag` writes: ROS 1 (one ``.bag`` file), ROS 2 in SQLite or MCAP
#: storage (a bag folder).
BAG_KINDS = ("ros1", "ros2-sqlite", "ros2-mcap")

#: The point-cloud files :func:`write_cloud_folder` writes.
CLOUD_SUFFIXES = (".bin", ".ply", ".pcd")


def write_cloud_folder(
    kitti_root: Path,
    out: Path,
    suffix: str,
    *,
    seq: str = "00",
    times: bool = True,
    gt: str | None = "tum",
    calib: bool = False,
) -> Path:
    """Rewrite a KITTI sequence's scans as a folder drive.

    One ``scan_N{suffix}`` file a scan: ``.bin`` copied as it is, ``.ply``/``.pcd`` written by
    Open3D as float32 x y z. Names are unpadded (``scan_10`` after ``scan_9``), so only a natural
    sort orders them right, which is what the folder reader must do.

    Args:
        kitti_root: the KITTI root holding ``seq``.
        out: the folder to create (it must not exist).
        suffix: ``.bin``, ``.ply`` or ``.pcd``.
        seq: the sequence's two-digit name.
        times: write ``times.txt`` (one timestamp in seconds a scan).
        gt: write the ground truth as ``poses.txt``: ``"tum"`` rows (``timestamp tx ty tz qx qy qz
            qw``, with a comment line first) or ``"kitti"`` rows (12 numbers); None: no GT file.
        calib: also copy ``calib.txt``; the GT is then camera 0's ``T_cam0_0_cam0_i`` (as KITTI's
            ``poses/XX.txt``), otherwise the LiDAR's ``T_velo_0_velo_i``.

    Returns:
        ``out``.

    Raises:
        ConfigError: an unknown ``suffix`` or ``gt``.
        OutputError: Open3D could not write a scan.
    """
    import shutil

    import open3d as o3d

    if suffix not in CLOUD_SUFFIXES:
        raise ConfigError(f"cloud folder suffix {suffix!r}: must be one of {', '.join(CLOUD_SUFFIXES)}")
    if gt not in ("tum", "kitti", None):
        raise ConfigError(f"ground truth format {gt!r}: must be 'tum', 'kitti' or None")
    (k,) = open_kitti(kitti_root, [seq])
    out.mkdir(parents=True)
    for i, p in enumerate(k.scan_paths):
        dst = out / f"scan_{i}{suffix}"
        if suffix == ".bin":
            shutil.copy(p, dst)
        else:
            pcd = o3d.t.geometry.PointCloud(o3d_tensor(k.load_scan(i)[:, :3].astype(np.float32)))
            if not o3d.t.io.write_point_cloud(dst, pcd):
                raise OutputError(f"Open3D could not write {dst}; check that the folder is writable")
    if times:
        (out / "times.txt").write_text("".join(f"{t:.6f}\n" for t in k.timestamps))
    if calib:
        shutil.copy(k.sequence_dir / "calib.txt", out / "calib.txt")
    if gt is not None:
        T = read_pose_rows(kitti_root / "poses" / f"{seq}.txt", len(k)) if calib else k.poses_velo
        if T is None:
            raise ConfigError(f"sequence {seq} of {kitti_root} has no ground truth to write; pass gt=None")
        if gt == "kitti":
            rows = [" ".join(f"{v:.12e}" for v in P[:3].ravel()) for P in T]
        else:
            from scipy.spatial.transform import Rotation

            q = Rotation.from_matrix(T[:, :3, :3]).as_quat()
            rows = [f"{t:.6f} " + " ".join(f"{v:.12e}" for v in (*P[:3, 3], *qi))
                    for t, P, qi in zip(k.timestamps, T, q)]
        header = "# GT: timestamp tx ty tz qx qy qz qw\n" if gt == "tum" else ""  # evo allows TUM comments
        (out / "poses.txt").write_text(header + "\n".join(rows) + "\n")
    return out


def write_bag(
    kitti_root: Path,
    out: Path,
    kind: str,
    *,
    seq: str = "00",
    topics: tuple[str, ...] = ("/points",),
    t0_ns: int = 1_700_000_000_000_000_000,
) -> Path:
    """Write a KITTI sequence's scans as a ROS bag of ``sensor_msgs/PointCloud2`` messages.

    Each scan becomes one message (fields x y z intensity, float32, frame ``velodyne``) on each of
    ``topics``, received 0.1 s apart from ``t0_ns``. Needs the optional ``rosbags`` package
    (``pip install 'hapose[ros]'``).

    Args:
        kitti_root: the KITTI root holding ``seq``.
        out: the bag to create: a ``.bag`` file for ``ros1``, a bag folder for ROS 2.
        kind: one of :data:`BAG_KINDS`: ``ros1``, ``ros2-sqlite`` or ``ros2-mcap``.
        seq: the sequence's two-digit name.
        topics: the topics to write every scan on.
        t0_ns: the first message's time (ns since the epoch).

    Returns:
        ``out``.

    Raises:
        ConfigError: an unknown ``kind``.
        MissingDependencyError: ``rosbags`` is not installed.
    """
    if kind not in BAG_KINDS:
        raise ConfigError(f"bag kind {kind!r}: must be one of {', '.join(BAG_KINDS)}")
    try:
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise MissingDependencyError("writing ROS bags needs rosbags: pip install 'hapose[ros]'") from None

    (k,) = open_kitti(kitti_root, [seq])
    ts = get_typestore(Stores.ROS1_NOETIC if kind == "ros1" else Stores.ROS2_HUMBLE)
    names = ("sensor_msgs/msg/PointCloud2", "sensor_msgs/msg/PointField", "std_msgs/msg/Header",
             "builtin_interfaces/msg/Time")
    PointCloud2, PointField, Header, Time = (ts.types[n] for n in names)
    # datatype 7: FLOAT32
    fields = [PointField(name=c, offset=4 * j, datatype=7, count=1) for j, c in enumerate(("x", "y", "z", "intensity"))]

    def message(i: int, t: int) -> Any:
        pts = k.load_scan(i).astype(np.float32)
        # ROS 1's Header has a sequence number, ROS 2's has none
        header = Header(stamp=Time(sec=t // 10**9, nanosec=t % 10**9), frame_id="velodyne",
                        **({"seq": i} if kind == "ros1" else {}))
        return PointCloud2(header=header, height=1, width=len(pts), fields=fields, is_bigendian=False, point_step=16,
                           row_step=16 * len(pts), data=pts.view(np.uint8).ravel(), is_dense=True)

    if kind == "ros1":
        from rosbags.rosbag1 import Writer as Writer1

        with Writer1(out) as w1:
            conns1 = [w1.add_connection(tp, "sensor_msgs/msg/PointCloud2", typestore=ts) for tp in topics]
            for i in range(len(k)):
                t = t0_ns + i * 100_000_000
                for c1 in conns1:
                    w1.write(c1, t, ts.serialize_ros1(message(i, t), c1.msgtype))
    else:
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.rosbag2 import Writer as Writer2

        plugin = StoragePlugin.MCAP if kind == "ros2-mcap" else StoragePlugin.SQLITE3
        with Writer2(out, version=8, storage_plugin=plugin) as w2:
            conns2 = [w2.add_connection(tp, "sensor_msgs/msg/PointCloud2", typestore=ts) for tp in topics]
            for i in range(len(k)):
                t = t0_ns + i * 100_000_000
                for c2 in conns2:
                    w2.write(c2, t, ts.serialize_cdr(message(i, t), c2.msgtype))
    return out
