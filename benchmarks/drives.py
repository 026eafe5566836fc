"""Preprocessing throughput by drive format: the same simulated scans as the KITTI layout (read by
the dask workers), a folder of .pcd files and a ROS 1 bag (both read in order by the driver
through kiss-icp's loaders and handed to the workers), side by side in one run.

Each repeat runs the formats in turn into fresh stores on one already-started local cluster;
the figures are medians over the repeats, and the ratios are to the KITTI layout's median.

Usage: ``python benchmarks/drives.py [--frames 120] [--config fast] [--workers 2] [--repeats 3]
[--json out.json]``
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import tempfile
import time
from pathlib import Path


def main() -> None:
    from hapose.datasets.sim import simulate_sequence, write_bag, write_cloud_folder
    from hapose.pipelines.cluster import dask_client
    from hapose.pipelines.preprocess import run_preprocess
    from hapose.preprocess import load_preprocess_config

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--config", default="fast")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()

    cfg = load_preprocess_config(args.config)
    work = Path(tempfile.mkdtemp(prefix="hapose-drives-"))
    try:
        simulate_sequence(work / "kitti", "00", num_frames=args.frames, seed=4)
        drives = {
            "kitti": work / "kitti",
            "folder-pcd": write_cloud_folder(work / "kitti", work / "pcd", ".pcd"),
            "rosbag-ros1": write_bag(work / "kitti", work / "drive.bag", "ros1"),
        }
        seconds: dict[str, list[float]] = {k: [] for k in drives}
        with dask_client(workers=args.workers) as client:
            for r in range(args.repeats):
                for name, drive in drives.items():
                    store = work / f"{name}-{r}.zarr"
                    t0 = time.perf_counter()
                    run_preprocess(drive, store, config=cfg, client=client, progress=False)
                    seconds[name].append(time.perf_counter() - t0)
                    shutil.rmtree(store)
        base = statistics.median(seconds["kitti"])
        result = {
            "frames": args.frames, "config": args.config, "workers": args.workers, "repeats": args.repeats,
            "formats": {
                k: {"median_seconds": statistics.median(v), "scans_per_second": args.frames / statistics.median(v),
                    "ratio_to_kitti": statistics.median(v) / base, "seconds": v}
                for k, v in seconds.items()
            },
        }
        print(f"{args.frames} simulated scans, preset {args.config}, {args.workers} workers, "
              f"medians of {args.repeats}")
        print(f"{'format':<14}{'s':>8}{'scans/s':>10}{'vs kitti':>10}")
        for k, v in result["formats"].items():
            print(f"{k:<14}{v['median_seconds']:>8.2f}{v['scans_per_second']:>10.1f}{v['ratio_to_kitti']:>10.2f}")
        if args.json:
            args.json.write_text(json.dumps(result, indent=2))
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
