"""A synthetic street for the registration tests: world points with normals, a drive along it and
each scan's rows in its own frame (the store's x y z nx ny nz), with noise on the points only.

A plain module beside the tests that use it (pytest puts a test folder without ``__init__.py`` on
``sys.path``), imported as ``from street import drive``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from hapose.geometry import inverse, make_se3


def street(rng: np.random.Generator) -> np.ndarray:
    """World points with normals ``(N, 6)``: two facades with recesses, poles and boxes along a
    90 m street, so every direction of motion is constrained (no ground: the store removes it)."""
    parts = []

    def plane(origin, u, v, normal, n):
        a, b = rng.uniform(0, 1, (2, n))
        pts = origin + a[:, None] * u + b[:, None] * v
        parts.append(np.hstack([pts, np.tile(normal, (n, 1))]))

    for x0 in range(-10, 90, 10):
        depth = rng.uniform(0, 2)
        for side in (-1, 1):
            y = side * (8 + depth)
            plane(np.array([x0, y, 0]), np.array([7, 0, 0]), np.array([0, 0, rng.uniform(4, 12)]),
                  np.array([0, -side, 0.0]), 500)
            plane(np.array([x0 + 7, side * 8, 0]), np.array([0, side * depth, 0]), np.array([0, 0, 6]),
                  np.array([-1.0, 0, 0]), 100)
        for _ in range(2):  # poles: cylinders
            c = np.array([rng.uniform(x0, x0 + 10), rng.choice([-6.0, 6.0]), 0])
            th, z = rng.uniform(0, 2 * np.pi, 150), rng.uniform(0, 5, 150)
            nrm = np.stack([np.cos(th), np.sin(th), np.zeros_like(th)], 1)
            parts.append(np.hstack([c + 0.2 * nrm + np.stack([0 * z, 0 * z, z], 1), nrm]))
        box = np.array([rng.uniform(x0, x0 + 10), rng.uniform(-4, 4), 0.0])
        plane(box + [0, 0, 1.5], np.array([2, 0, 0]), np.array([0, 1.5, 0]), np.array([0, 0, 1.0]), 150)
        plane(box, np.array([2, 0, 0]), np.array([0, 0, 1.5]), np.array([0, -1.0, 0]), 150)
    return np.concatenate(parts)


def drive(num: int, rng: np.random.Generator, step: float = 1.5, yaw: float = 0.01):
    """True poses ``T_world_k`` along the street and each scan's rows in its own frame."""
    world = street(rng)
    poses = [np.eye(4)]
    for k in range(1, num):
        S = make_se3(Rotation.from_euler("zyx", [yaw, 0.002 * np.sin(k), 0.0]).as_matrix(), [step, 0.05 * np.cos(k), 0])
        poses.append(poses[-1] @ S)
    poses = np.stack(poses)
    return poses, scans_at(world, poses, rng)


def round_trip(num: int, rng: np.random.Generator, step: float = 1.5):
    """True poses out along the street (``num`` scans), a U-turn and back in the other lane (``num``
    scans): a drive that revisits the whole street in the opposite direction, and its scans."""
    world = street(rng)
    out = [make_se3(np.eye(3), [k * step, 0.0, 0.0]) for k in range(num)]
    x_end = (num - 1) * step
    turn = [make_se3(Rotation.from_euler("z", a).as_matrix(), [x_end + 2.0 * np.sin(a), 2.0 - 2.0 * np.cos(a), 0.0])
            for a in np.linspace(0, np.pi, 6)[1:-1]]
    back = [make_se3(Rotation.from_euler("z", np.pi).as_matrix(), [x_end - k * step, 4.0, 0.0]) for k in range(num)]
    poses = np.stack(out + turn + back)
    return poses, scans_at(world, poses, rng)


def scans_at(world: np.ndarray, poses: np.ndarray, rng: np.random.Generator) -> list[np.ndarray]:
    """Each pose's scan of the ``world`` points within 40 m, in its own frame (3,000 points, 1 cm noise)."""
    scans = []
    for T in poses:
        T_k_w = inverse(T)
        p = world[:, :3] @ T_k_w[:3, :3].T + T_k_w[:3, 3]
        n = world[:, 3:] @ T_k_w[:3, :3].T
        near = np.linalg.norm(p, axis=1) < 40
        idx = np.flatnonzero(near)
        idx = rng.choice(idx, size=min(len(idx), 3000), replace=False)
        scans.append(np.hstack([p[idx] + rng.normal(0, 0.01, (len(idx), 3)), n[idx]]).astype(np.float32))
    return scans


def perturbed(poses: np.ndarray, rng: np.random.Generator, t_sigma: float, r_sigma: float) -> np.ndarray:
    """``poses`` re-chained from the first with every step moved by Gaussian noise (``t_sigma`` m,
    ``r_sigma`` rad a step), so the error grows along the drive as odometry's does."""
    out = [np.eye(4)]
    for k in range(1, len(poses)):
        step = inverse(poses[k - 1]) @ poses[k]
        noise = make_se3(Rotation.from_rotvec(rng.normal(0, r_sigma, 3)).as_matrix(), rng.normal(0, t_sigma, 3))
        out.append(out[-1] @ step @ noise)
    return np.stack(out)


def pose_errors(est: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """The largest translation error (m, per axis) and rotation error (rad) of ``est`` ``(F, 4, 4)``."""
    d = np.einsum("kba,kbc->kac", est[:, :3, :3], truth[:, :3, :3])
    angles = np.arccos(np.clip((np.trace(d, axis1=1, axis2=2) - 1) / 2, -1, 1))
    return float(np.abs(est[:, :3, 3] - truth[:, :3, 3]).max()), float(angles.max())
