"""Addendum of 2026-12-20: two more exact neighbour searches against the open3d-zorder normals step.

On the first scan of each sample sequence at the paper preset (crop, correction, voxel 0.05 m; no
ground removal, so 83k-92k points), CPU time of one thread, best of 3: the whole normals step of
``open3d-zorder``; Open3D's tensor ``NearestNeighborSearch.hybrid_search`` (a hash grid) and
pykdtree's ``KDTree.query`` (``pip install pykdtree``, not a hapose dependency), the search alone.

Run from the repository root: ``OMP_NUM_THREADS=1 python experiments/2026-12-17-normals-speed/searches_2026-12-20.py``.
"""

import glob
import time

import numpy as np
import open3d as o3d

from hapose.datasets.kitti import read_scan_file
from hapose.preprocess import load_preprocess_config, steps

cfg = load_preprocess_config("paper")
r, k = cfg.normals.radius, cfg.normals.max_nn


def points(path):
    pts = steps.crop_range(read_scan_file(path), cfg.crop.min_range, cfg.crop.max_range)
    pts = steps.correct_vertical_angle(pts, cfg.correction.angle_deg)
    return steps.voxel_downsample(pts, cfg.voxel.size)


def zorder_normals(pts):
    return steps.estimate_normals(pts, r, k, "open3d-zorder")


def hash_grid_search(pts):
    xyz = o3d.core.Tensor(np.ascontiguousarray(pts[steps.zorder_permutation(pts[:, :3], r / 10), :3], np.float64))
    nns = o3d.core.nns.NearestNeighborSearch(xyz)
    nns.hybrid_index(r)
    return nns.hybrid_search(xyz, r, k)


def pykdtree_search(pts, leaf=16):
    from pykdtree.kdtree import KDTree

    xyz = np.ascontiguousarray(pts[steps.zorder_permutation(pts[:, :3], r / 10), :3], np.float32)
    return KDTree(xyz, leafsize=leaf).query(xyz, k=k, distance_upper_bound=r)


for path in [sorted(glob.glob(f"../shared/kitti/sequences/{s}/velodyne/*.bin"))[0] for s in ("00", "03", "05", "07")]:
    pts = points(path)
    for name, fn in (("open3d-zorder normals", zorder_normals), ("open3d hash-grid search", hash_grid_search),
                     ("pykdtree search", pykdtree_search)):
        best = float("inf")
        for _ in range(3):
            t0 = time.process_time()
            fn(pts)
            best = min(best, time.process_time() - t0)
        print(f"{path.split('/')[-3]} {len(pts)} points: {name} {best * 1000:.0f} ms", flush=True)
