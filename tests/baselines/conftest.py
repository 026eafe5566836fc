"""A tiny synthetic street scanned along a known drive, for the baselines' unit tests."""

from __future__ import annotations

import numpy as np
import pytest

from hapose.baselines import ArrayScans
from hapose.geometry import inverse, make_se3, rotation_about_axis


def street(rng: np.random.Generator, n: int = 6000) -> np.ndarray:
    """``(n, 3)`` points on a street in the world frame (x along it, z up): the ground, two
    facades with recessed bays (they fix the position along the street) and four boxes."""
    k = n // 6
    parts = [np.c_[rng.uniform(-15, 15, k), rng.uniform(-7, 7, k), np.full(k, -1.7)]]
    for y in (-7.0, 7.0):
        x, z = rng.uniform(-15, 15, k), rng.uniform(-1.7, 3.0, k)
        parts.append(np.c_[x, np.where(np.floor(x / 3) % 2 == 0, y, 1.1 * y), z])
    for cx, cy, s in ((4, 3, 1.5), (-6, -2.5, 2.0), (10, -4, 1.2), (-11, 4, 1.8)):
        m = k // 4
        face, u, v = rng.integers(0, 5, m), rng.uniform(-s / 2, s / 2, m), rng.uniform(-s / 2, s / 2, m)
        p = np.zeros((m, 3))
        for f, (a, b, c) in enumerate([(0, 1, 2), (0, 1, 2), (1, 0, 2), (1, 0, 2), (2, 0, 1)]):
            sel = face == f
            p[sel, a] = (1 if f % 2 == 0 else -1) * s / 2
            p[sel, b], p[sel, c] = u[sel], v[sel]
        parts.append(p + [cx, cy, s / 2 - 1.7])
    return np.vstack(parts)


def drive(num_scans: int, step_m: float = 0.3, yaw_rad: float = 0.03) -> np.ndarray:
    """``(F, 4, 4)`` LiDAR poses ``T_0_k``: each scan ``step_m`` forward, 5 cm left, then a turn."""
    S = make_se3(rotation_about_axis(np.array([0.0, 0.0, 1.0]), np.array(yaw_rad)), np.array([step_m, 0.05, 0.0]))
    T = [np.eye(4)]
    for _ in range(num_scans - 1):
        T.append(T[-1] @ S)
    return np.stack(T)


def scan_drive(T: np.ndarray, seed: int = 0) -> ArrayScans:
    """The street seen from each pose: scan k holds freshly sampled points in its own frame."""
    out = []
    for k, P in enumerate(T):
        Pinv = inverse(P)
        pts = street(np.random.default_rng([seed, k]))
        out.append((pts @ Pinv[:3, :3].T + Pinv[:3, 3]).astype(np.float32))
    return ArrayScans(tuple(out))


@pytest.fixture(scope="module")
def street_window():
    """Five scans of the synthetic street and their true poses."""
    T = drive(5)
    return T, scan_drive(T)


@pytest.fixture(scope="module")
def street_drive():
    """Seven scans (two windows of 4 sharing scan 3) and their true poses."""
    T = drive(7)
    return T, scan_drive(T, seed=1)
