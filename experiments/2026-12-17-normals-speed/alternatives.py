"""Normal estimation at the paper preset (radius 0.5 m, max_nn 30): the approaches weighed against
today's (Open3D in the voxel step's order), on real scans, one thread.

For each approach: CPU ms per scan (thread time, median over scans x repeats, approaches
interleaved) and the angle to today's normals (orientation included) over every point.

Usage: ``python experiments/2026-12-17-normals-speed/alternatives.py [--kitti ../shared/kitti]``
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

RADIUS, MAX_NN = 0.5, 30


def paper_clouds(root: Path) -> list[np.ndarray]:
    """One scan of each sample sequence, through the paper preset's steps before normals."""
    from hapose.datasets import open_kitti
    from hapose.preprocess import load_preprocess_config, preprocess_scan

    cfg = load_preprocess_config("paper")
    clouds = []
    for seq in open_kitti(root):
        r = preprocess_scan(seq.load_scan(0), int(seq.frame_ids[0]), cfg)
        clouds.append(r.points[: r.num_points][:, [0, 1, 2, 6]].copy())
    return clouds


def o3d_normals(xyz, param, order=None):
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(xyz if order is None else xyz[order],
                                                                        dtype=np.float64)))
    pcd.estimate_normals(param)
    pcd.orient_normals_towards_camera_location(np.zeros(3))
    n = np.asarray(pcd.normals)
    if order is None:
        return n
    out = np.empty_like(n)
    out[order] = n
    return out


def o3d_tensor_normals(xyz, dtype, order):
    import open3d as o3d

    pcd = o3d.t.geometry.PointCloud(o3d.core.Tensor(np.ascontiguousarray(xyz[order], dtype=dtype)))
    pcd.estimate_normals(max_nn=MAX_NN, radius=RADIUS)
    pcd.orient_normals_towards_camera_location(o3d.core.Tensor(np.zeros(3, dtype=dtype)))
    out = np.empty((len(xyz), 3))
    out[order] = pcd.point.normals.numpy()
    return out


def smallest_eigenvector(c00, c01, c02, c11, c12, c22):
    """Batched closed-form unit eigenvector of the smallest eigenvalue of symmetric 3x3 matrices
    (trigonometric eigenvalue, then the largest cross product of two rows of A - lambda I)."""
    s = np.maximum.reduce([np.abs(c) for c in (c00, c01, c02, c11, c12, c22)])
    s = np.where(s > 0, s, 1.0)
    a00, a01, a02, a11, a12, a22 = (c / s for c in (c00, c01, c02, c11, c12, c22))
    q = (a00 + a11 + a22) / 3
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p = np.sqrt((b00**2 + b11**2 + b22**2 + 2 * (a01**2 + a02**2 + a12**2)) / 6)
    pz = np.where(p > 0, p, 1.0)
    det = b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02) + a02 * (a01 * a12 - b11 * a02)
    lam = q + 2 * p * np.cos(np.arccos(np.clip(det / (2 * pz**3), -1, 1)) / 3 + 2 * np.pi / 3)
    m00, m11, m22 = a00 - lam, a11 - lam, a22 - lam
    cands = [np.stack([a01 * a12 - a02 * m11, a02 * a01 - m00 * a12, m00 * m11 - a01 * a01], 1),
             np.stack([a01 * m22 - a02 * a12, a02 * a02 - m00 * m22, m00 * a12 - a01 * a02], 1),
             np.stack([m11 * m22 - a12 * a12, a12 * a02 - a01 * m22, a01 * a12 - m11 * a02], 1)]
    norms = np.stack([np.einsum("ij,ij->i", c, c) for c in cands], 1)
    best = np.argmax(norms, axis=1)
    v = np.choose(best[:, None], cands)
    nv = np.sqrt(norms[np.arange(len(best)), best])
    out = np.divide(v, nv[:, None], out=np.tile([0.0, 0.0, 1.0], (len(v), 1)), where=nv[:, None] > 0)
    return out


def numpy_normals(xyz, order, max_nn=MAX_NN, eps=0.0, queries=None):
    """cKDTree hybrid search (max_nn nearest within RADIUS) + vectorised covariance + closed-form
    eigenvector, oriented towards the sensor; ``queries``: only those rows (indices) get normals."""
    from scipy.spatial import cKDTree

    xs = np.asarray(xyz[order], dtype=np.float64)
    n = len(xs)
    tree = cKDTree(xs, balanced_tree=False, compact_nodes=False)
    qi = np.arange(n) if queries is None else queries
    d, idx = tree.query(xs[qi], k=max_nn, eps=eps, distance_upper_bound=RADIUS)
    miss = idx == n
    idx[miss] = np.broadcast_to(qi[:, None], idx.shape)[miss]  # the point itself: adds nothing centred
    cnt = (max_nn - miss.sum(1)).astype(np.float64)
    X, Y, Z = (xs[:, k][idx] - xs[qi, k : k + 1] for k in range(3))
    mx, my, mz = X.sum(1) / cnt, Y.sum(1) / cnt, Z.sum(1) / cnt

    def c(a, b, ma, mb):
        return np.einsum("ij,ij->i", a, b) / cnt - ma * mb

    nrm = smallest_eigenvector(c(X, X, mx, mx), c(X, Y, mx, my), c(X, Z, mx, mz), c(Y, Y, my, my),
                               c(Y, Z, my, mz), c(Z, Z, mz, mz))
    nrm[cnt < 3] = (0, 0, 1)
    nrm[np.einsum("ij,ij->i", nrm, xs[qi]) > 0] *= -1
    if queries is not None:
        return nrm
    out = np.empty_like(nrm)
    out[order] = nrm
    return out


def subsample_normals(xyz, order, cell):
    """Normals of one point per ``cell`` (its first), neighbourhoods in the full cloud, copied to
    the cell's other points."""
    xs = xyz[order]
    _, first, inv = np.unique(np.floor(xs / cell).astype(np.int64), axis=0, return_index=True, return_inverse=True)
    rep_normals = numpy_normals(xyz, order, queries=first)
    out = np.empty((len(xyz), 3))
    out[order] = rep_normals[inv.ravel()]
    return out


def angles_deg(a, b):
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), np.einsum("ij,ij->i", a, b)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kitti", type=Path, default=Path(os.environ.get("HAPOSE_KITTI_SAMPLE", "../shared/kitti")))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()

    import open3d as o3d

    from hapose.preprocess.steps import zorder_permutation

    o3d.utility.set_max_threads(1)
    hybrid = o3d.geometry.KDTreeSearchParamHybrid(radius=RADIUS, max_nn=MAX_NN)
    approaches = {
        "open3d (today)": lambda x, z: o3d_normals(x, hybrid),
        "open3d-zorder (new)": lambda x, z: o3d_normals(x, hybrid, z),
        "open3d KNN-only 30, z-order": lambda x, z: o3d_normals(x, o3d.geometry.KDTreeSearchParamKNN(MAX_NN), z),
        "open3d hybrid max_nn 20, z-order": lambda x, z: o3d_normals(x, o3d.geometry.KDTreeSearchParamHybrid(
            radius=RADIUS, max_nn=20), z),
        "open3d tensor API f64, z-order": lambda x, z: o3d_tensor_normals(x, np.float64, z),
        "open3d tensor API f32, z-order": lambda x, z: o3d_tensor_normals(x, np.float32, z),
        "cKDTree + numpy eigen, z-order": lambda x, z: numpy_normals(x, z),
        "cKDTree eps 0.5 + numpy": lambda x, z: numpy_normals(x, z, eps=0.5),
        "cKDTree max_nn 15 + numpy": lambda x, z: numpy_normals(x, z, max_nn=15),
        "subsample 0.1 m cells": lambda x, z: subsample_normals(x, z, 0.1),
        "subsample 0.2 m cells": lambda x, z: subsample_normals(x, z, 0.2),
    }
    clouds = paper_clouds(args.kitti)
    orders = [zorder_permutation(c[:, :3], RADIUS / 10) for c in clouds]
    times = {k: [] for k in approaches}
    normals: dict[str, list[np.ndarray]] = {k: [None] * len(clouds) for k in approaches}
    for f in approaches.values():  # warm-up
        f(clouds[0][:, :3], orders[0])
    for rep in range(args.repeats):
        for j, (cloud, z) in enumerate(zip(clouds, orders)):
            keys = list(approaches) if (rep + j) % 2 == 0 else list(approaches)[::-1]
            for k in keys:
                t = time.thread_time()
                normals[k][j] = approaches[k](cloud[:, :3], z)
                times[k].append(time.thread_time() - t)
    ref = np.concatenate(normals["open3d (today)"])
    today = np.median(times["open3d (today)"])
    rows = {}
    print(f"{len(clouds)} scans ({', '.join(str(len(c)) for c in clouds)} points), {args.repeats} repeats, "
          "CPU ms per scan (one thread)")
    print(f"{'approach':<34} {'ms':>7} {'vs today':>8} {'<=2 deg':>8} {'p99 deg':>8}")
    for k in approaches:
        ang = angles_deg(ref, np.concatenate(normals[k]))
        rows[k] = {"ms": float(np.median(times[k]) * 1000), "speedup": float(today / np.median(times[k])),
                   "within_2_deg": float(np.mean(ang <= 2)), "p99_deg": float(np.percentile(ang, 99))}
        r = rows[k]
        print(f"{k:<34} {r['ms']:7.1f} {r['speedup']:7.2f}x {r['within_2_deg'] * 100:7.2f}% {r['p99_deg']:8.3g}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
