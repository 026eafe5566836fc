"""How sharp a point-cloud map is: the mean point-to-plane spread of its local neighbourhoods.

For a map point ``p`` with ``k`` nearest neighbours (``p`` among them), the spread is
``sqrt(lambda_min)`` of their 3x3 covariance: the RMS distance of the neighbours to the plane
fitted to them by least squares. Scans moved by a good trajectory put each wall, kerb and road
surface in one place, so the neighbourhoods are thin (a spread of a few centimetres, what the
sensor's noise and the voxel size leave); a wrong trajectory puts copies of a surface side by
side and the neighbourhoods thicken. The figure is in metres: lower is sharper.

It depends on the map's voxel size and on ``k`` (the neighbourhood's extent is about
``voxel * sqrt(k)`` on a surface), so compare maps made with the same ``--voxel`` and ``k``.
"""

from __future__ import annotations

import numpy as np


def local_plane_spread(points: np.ndarray, k: int = 20, queries: np.ndarray | None = None,
                       chunk: int = 50_000) -> np.ndarray:
    """Per query point, the RMS distance of its ``k`` nearest map points to their best-fit plane.

    Args:
        points: ``(M, 3)`` the map (m), ``M >= k``.
        k: neighbours per neighbourhood, the query point included when it is a map point (>= 3).
        queries: ``(Q, 3)`` where to measure; default every map point.
        chunk: queries per batch (bounds the ``(chunk, k, 3)`` neighbourhoods held at once).

    Returns:
        ``(Q,)`` float64 spreads (m): ``sqrt`` of the smallest eigenvalue of each neighbourhood's
        covariance.

    Raises:
        ValueError: ``k < 3`` or fewer than ``k`` points.
    """
    from scipy.spatial import cKDTree

    points = np.asarray(points, dtype=np.float64)
    if k < 3:
        raise ValueError(f"k = {k}: a plane needs at least 3 neighbours")
    if len(points) < k:
        raise ValueError(f"{len(points)} points: the spread needs at least k = {k}")
    queries = points if queries is None else np.asarray(queries, dtype=np.float64)
    tree = cKDTree(points)
    out = np.empty(len(queries))
    for start in range(0, len(queries), chunk):
        _, idx = tree.query(queries[start:start + chunk], k=k)
        nb = points[idx]  # (q, k, 3)
        centred = nb - nb.mean(axis=1, keepdims=True)
        cov = np.einsum("qki,qkj->qij", centred, centred) / k
        # eigvalsh sorts ascending; rounding can leave a flat patch's smallest slightly below 0
        out[start:start + chunk] = np.sqrt(np.clip(np.linalg.eigvalsh(cov)[:, 0], 0.0, None))
    return out


def plane_spread(points: np.ndarray, k: int = 20, max_queries: int | None = 20_000, seed: int = 0) -> float:
    """The map's sharpness: the mean of :func:`local_plane_spread` (m; lower is sharper).

    Args:
        points: ``(M, 3)`` the map (m).
        k: neighbours per neighbourhood (>= 3).
        max_queries: measure at most this many map points, a seeded uniform sample (the
            neighbourhoods still come from the whole map); ``None`` measures every point.
        seed: the sample's seed, so the same map gives the same figure.

    Raises:
        ValueError: ``k < 3`` or fewer than ``k`` points.
    """
    points = np.asarray(points, dtype=np.float64)
    queries = points
    if max_queries is not None and len(points) > max_queries:
        queries = points[np.sort(np.random.default_rng(seed).choice(len(points), max_queries, replace=False))]
    return float(local_plane_spread(points, k, queries).mean())
