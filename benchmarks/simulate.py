"""Scans simulated per second: ``.venv/bin/python benchmarks/simulate.py [--frames 20] [--runs 3]``.

Each run writes a fresh drive (scene building, ray casting and KITTI files, all included) to a
temporary folder; prints the median scans/s over the runs, the split between building the scene
(meshes and Open3D scenes, plus the route) and casting rays/writing scans, and points per scan.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20, help="scans per run")
    ap.add_argument("--runs", type=int, default=3, help="repeated runs (seeds 0, 1, ...)")
    args = ap.parse_args()

    import numpy as np
    import open3d  # noqa: F401  (imported up front: its import time is not simulation time)

    from hapose.datasets.sim import simulate_drive

    rates, scene, cast, points, tris = [], [], [], [], []
    for run in range(args.runs):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            (r,) = simulate_drive(Path(tmp) / "kitti", "00", args.frames, seed=run, progress=False)
            wall = time.perf_counter() - t0
        rates.append(args.frames / wall)
        scene.append(r.scene_seconds)
        cast.append(r.raycast_seconds)
        points.append(r.points_per_scan)
        tris.append(r.num_triangles)
        print(
            f"run {run}: {args.frames} scans in {wall:.2f} s = {rates[-1]:.1f} scans/s "
            f"(scene {r.scene_seconds:.2f} s, rays+write {r.raycast_seconds:.2f} s, {r.num_triangles} triangles)"
        )
    pts = np.concatenate(points)
    print(f"cpu cores: {os.cpu_count()}, Open3D ray casting on 1 thread")
    print(f"scans/s (median of {args.runs} runs of {args.frames} scans): {statistics.median(rates):.1f}")
    print(
        f"time split (median): scene build {statistics.median(scene):.2f} s, "
        f"ray casting + writing {statistics.median(cast) / args.frames * 1000:.0f} ms/scan"
    )
    print(f"points/scan: mean {pts.mean():.0f}, min {pts.min()}, max {pts.max()}")


if __name__ == "__main__":
    main()
