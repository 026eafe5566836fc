"""Per-scan preprocessing steps, one pure function each.

Every function takes and returns plain numpy arrays in the LiDAR frame of the scan; rows are
points. Input scans are ``(N, 4)`` x y z reflectance; after :func:`estimate_normals` they are
``(N, 7)`` x y z nx ny nz reflectance (:data:`CHANNELS`). Randomised steps take an explicit seed,
so a scan always gives the same output whatever process or worker computes it.
"""

from __future__ import annotations

import numpy as np

CHANNELS = ("x", "y", "z", "nx", "ny", "nz", "reflectance")


def scan_seed(frame_id: int, seed: int = 0) -> np.random.SeedSequence:
    """The seed of every random choice made for one scan: (config seed, frame id)."""
    return np.random.SeedSequence([int(seed), int(frame_id)])


def ground_seed(seed: np.random.SeedSequence) -> np.random.SeedSequence:
    """The seed of a scan's ground subsample, drawn apart from its points' (:func:`scan_seed`)."""
    return np.random.SeedSequence(seed.entropy, spawn_key=(*seed.spawn_key, 1))


PLAUSIBLE_RANGE = 10_000.0
"""Metres: a point farther than that is no LiDAR return but a damaged value (and would overflow
the voxel grid's indices)."""


def _range_and_plausible(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    with np.errstate(invalid="ignore", over="ignore"):  # NaN, inf, huge values: rows dropped anyway
        r = np.linalg.norm(points[:, :3], axis=1)
        ok = r < PLAUSIBLE_RANGE  # False for NaN and inf too
        if points.shape[1] > 3:
            ok &= np.isfinite(points[:, 3:]).all(axis=1)
    return r, ok


def plausible_rows(points: np.ndarray) -> np.ndarray:
    """``(N,)`` bool: rows without NaN or inf whose point lies within :data:`PLAUSIBLE_RANGE`."""
    return _range_and_plausible(points)[1]


def crop_range(points: np.ndarray, min_range: float = 0.0, max_range: float | None = None) -> np.ndarray:
    """Keep the points whose distance to the sensor lies in ``[min_range, max_range)``; a point
    with a NaN, an infinite or an absurd value (a damaged file, :func:`plausible_rows`) is
    dropped whatever the range.

    Args:
        points: ``(N, C)``, columns 0-2 are x y z in metres.

    Returns:
        ``(M, C)`` the kept rows, in their original order.
    """
    r, keep = _range_and_plausible(points)
    keep &= r >= min_range
    if max_range is not None:
        keep &= r < max_range
    return points[keep]


def correct_vertical_angle(points: np.ndarray, angle_deg: float = 0.205) -> np.ndarray:
    """KITTI's vertical-angle fix: rotate each point by ``angle_deg`` about the horizontal axis
    perpendicular to its ray (``ray x z``), which lifts every ray slightly upwards.

    The HDL-64E intrinsics used for KITTI bend the scan into a shallow bowl; IMLS-SLAM and
    KISS-ICP undo it this way.

    Args:
        points: ``(N, C)``, columns 0-2 x y z.

    Returns:
        ``(N, C)`` float32, the other columns unchanged.
    """
    xyz = points[:, :3].astype(np.float64)
    axes = np.cross(xyz, np.array([0.0, 0.0, 1.0]))
    norm = np.linalg.norm(axes, axis=1, keepdims=True)
    k = np.divide(axes, norm, out=np.zeros_like(axes), where=norm > 0)
    # Rodrigues with k perpendicular to p: p' = p cos(a) + (k x p) sin(a).
    a = np.deg2rad(angle_deg)
    out = points.astype(np.float32, copy=True)
    out[:, :3] = xyz * np.cos(a) + np.cross(k, xyz) * np.sin(a)
    # A ray along z has no horizontal axis; leave it as it is.
    out[norm[:, 0] == 0, :3] = points[norm[:, 0] == 0, :3]
    return out


def _to_o3d(xyz: np.ndarray):
    import open3d as o3d

    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(xyz, dtype=np.float64)))


def voxel_downsample(points: np.ndarray, voxel_size: float) -> np.ndarray:
    """Open3D voxel downsampling: one point per occupied voxel, the mean of its points.

    Reflectance is averaged with the coordinates (carried through Open3D's colour channel).

    Args:
        points: ``(N, 4)`` x y z reflectance.
        voxel_size: voxel edge in metres.

    Returns:
        ``(M, 4)`` float32, ``M <= N``.
    """
    import open3d as o3d

    pcd = _to_o3d(points[:, :3])
    refl = np.repeat(points[:, 3:4].astype(np.float64), 3, axis=1)
    pcd.colors = o3d.utility.Vector3dVector(refl)
    down = pcd.voxel_down_sample(voxel_size)
    out = np.empty((len(down.points), 4), dtype=np.float32)
    out[:, :3] = np.asarray(down.points)
    out[:, 3] = np.asarray(down.colors)[:, 0]
    return out


def fit_ground_plane(
    points: np.ndarray,
    *,
    distance_threshold: float,
    ransac_n: int = 3,
    num_iterations: int = 1000,
    max_height: float = -1.0,
    max_tilt_deg: float = 10.0,
    max_candidates: int | None = None,
    seed: int = 0,
) -> np.ndarray | None:
    """RANSAC ground plane with Open3D ``segment_plane`` among the points below ``max_height``.

    Args:
        points: ``(N, C)``, columns 0-2 x y z in the LiDAR frame (z up).
        max_candidates: fit on a random subset of at most this many candidates (``None``: all).
        seed: seeds the subset and Open3D's RANSAC, so the plane is reproducible.

    Returns:
        ``(4,)`` plane ``a x + b y + c z + d = 0`` with unit normal pointing up (``c > 0``), or
        ``None`` when too few candidates exist or the best plane is tilted more than
        ``max_tilt_deg`` (a wall, not the ground).
    """
    import open3d as o3d

    candidates = points[points[:, 2] < max_height, :3]
    if len(candidates) < max(ransac_n, 10):
        return None
    if max_candidates is not None and len(candidates) > max_candidates:
        rng = np.random.default_rng(seed)
        candidates = candidates[np.sort(rng.choice(len(candidates), max_candidates, replace=False))]
    # Open3D's parallel RANSAC draws its samples in whichever thread runs an iteration, so the
    # plane depends on thread scheduling; one thread makes the seed decide alone.
    threads = o3d.utility.get_max_threads()
    o3d.utility.set_max_threads(1)
    try:
        o3d.utility.random.seed(int(seed))
        plane, _ = _to_o3d(candidates).segment_plane(distance_threshold, ransac_n, num_iterations)
    finally:
        o3d.utility.set_max_threads(threads)
    plane = np.asarray(plane, dtype=np.float64)
    plane /= np.linalg.norm(plane[:3])
    if plane[2] < 0:
        plane = -plane
    if np.degrees(np.arccos(np.clip(plane[2], -1.0, 1.0))) > max_tilt_deg:
        return None
    return plane


def split_plane(
    points: np.ndarray, plane: np.ndarray | None, distance_threshold: float
) -> tuple[np.ndarray, np.ndarray]:
    """Split the points into those farther than ``distance_threshold`` from ``plane`` and those on
    it (``None``: all kept, none on it).

    Args:
        points: ``(N, C)``, columns 0-2 x y z.
        plane: ``(4,)`` unit-normal plane coefficients.

    Returns:
        ``(kept (M, C), on the plane (N - M, C))``, each in the points' order.
    """
    if plane is None:
        return points, points[:0]
    on = np.abs(points[:, :3].astype(np.float64) @ plane[:3] + plane[3]) < distance_threshold
    return points[~on], points[on]


def remove_plane(points: np.ndarray, plane: np.ndarray | None, distance_threshold: float) -> np.ndarray:
    """Drop the points within ``distance_threshold`` of ``plane`` (``None`` keeps all): the kept
    rows of :func:`split_plane`, in order (``points`` itself when ``plane`` is ``None``)."""
    if plane is None:
        return points
    return split_plane(points, plane, distance_threshold)[0]


NORMALS_METHODS = ("open3d", "open3d-zorder")
"""Values of ``normals.method``: the order in which Open3D's search sees a scan's points (see
:func:`estimate_normals`)."""

_ZORDER_BITS = 21  # bits per axis: three of them fill 63 bits of a uint64 code


def _spread_bits(v: np.ndarray) -> np.ndarray:
    """Insert two zero bits after each of the low 21 bits of ``v`` (uint64): the Morton interleave."""
    for shift, mask in ((32, 0x1F00000000FFFF), (16, 0x1F0000FF0000FF), (8, 0x100F00F00F00F00F),
                        (4, 0x10C30C30C30C30C3), (2, 0x1249249249249249)):
        v = (v | (v << np.uint64(shift))) & np.uint64(mask)
    return v


def zorder_permutation(xyz: np.ndarray, cell: float) -> np.ndarray:
    """The order of points along a Z-order (Morton) curve over cubic cells of ``cell`` metres.

    Points close in space are mostly close in this order, so a search that walks the points in it
    reads memory nearly in sequence.

    Args:
        xyz: ``(N, 3)`` finite coordinates, ``N >= 1``.
        cell: cell edge in metres; points of one cell keep their relative order (a stable sort).

    Returns:
        ``(N,)`` indices into ``xyz``; the same for the same input on any machine.
    """
    xyz = np.asarray(xyz, dtype=np.float64)
    cells = np.floor((xyz - xyz.min(axis=0)) / cell)
    # Beyond 2**21 cells along an axis (105 km at 5 cm) the far cells merge: still an order, less local.
    q = np.minimum(cells, 2**_ZORDER_BITS - 1).astype(np.uint64)
    code = _spread_bits(q[:, 0]) | (_spread_bits(q[:, 1]) << np.uint64(1)) | (_spread_bits(q[:, 2]) << np.uint64(2))
    return np.argsort(code, kind="stable")


def estimate_normals(points: np.ndarray, radius: float, max_nn: int, method: str = "open3d") -> np.ndarray:
    """Open3D normal estimation (PCA over a hybrid search: the ``max_nn`` nearest neighbours
    within ``radius``), each normal oriented towards the sensor at the origin.

    ``method`` is the order in which Open3D sees the points, which changes its speed, not the
    neighbourhoods: ``"open3d"`` as given (the voxel step leaves them in hash order, which makes
    the KD-tree search jump about memory); ``"open3d-zorder"`` along a Z-order curve
    (:func:`zorder_permutation`, cells of ``radius / 10``), the normals put back in the points'
    order: consecutive queries then read neighbouring memory, which pays on scans too large for
    the cache (the paper preset's). The neighbourhoods are the same, so are the normals; they
    could differ only where two neighbours are exactly as far for the ``max_nn``-th place.
    ``experiments/2026-12-17-normals-speed/`` measured both the speed and the identical normals.

    Args:
        points: ``(N, 4)`` x y z reflectance.
        method: one of :data:`NORMALS_METHODS`.

    Returns:
        ``(N, 7)`` float32 x y z nx ny nz reflectance (:data:`CHANNELS`) in the order of
        ``points``, unit normals; a point with fewer than 3 neighbours gets Open3D's fallback
        ``(0, 0, 1)``, turned towards the sensor like the others.
    """
    import open3d as o3d

    if method not in NORMALS_METHODS:
        raise ValueError(f"unknown normals method {method!r}; expected one of {', '.join(NORMALS_METHODS)}")
    out = np.zeros((len(points), 7), dtype=np.float32)
    out[:, :3] = points[:, :3]
    out[:, 6] = points[:, 3]
    if len(points) == 0:
        return out
    order = zorder_permutation(points[:, :3], radius / 10) if method == "open3d-zorder" else None
    pcd = _to_o3d(points[:, :3] if order is None else points[order, :3])
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=max_nn))
    pcd.orient_normals_towards_camera_location(np.zeros(3))
    normals = np.nan_to_num(np.asarray(pcd.normals), nan=0.0)
    if order is None:
        out[:, 3:6] = normals
    else:
        out[order, 3:6] = normals
    return out


def pad_points(points: np.ndarray, max_points: int, seed: np.random.SeedSequence | int) -> tuple[np.ndarray, int]:
    """Bring a scan to exactly ``max_points`` rows.

    Above ``max_points`` a uniform random subsample without replacement is kept, in the original
    point order; below it, zero rows follow the points.

    Args:
        points: ``(N, C)``.
        max_points: P_max.
        seed: the scan's seed (see :func:`scan_seed`).

    Returns:
        ``(padded (P_max, C) float32, valid count)``; rows ``[count:]`` are zeros.
    """
    n, c = points.shape
    padded = np.zeros((max_points, c), dtype=np.float32)
    if n > max_points:
        rng = np.random.default_rng(seed)
        keep = np.sort(rng.choice(n, size=max_points, replace=False))
        padded[:] = points[keep]
        return padded, max_points
    padded[:n] = points
    return padded, n
