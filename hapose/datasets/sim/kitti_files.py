"""The KITTI odometry text files of a simulated sequence: ``calib.txt``, ``times.txt``, poses."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hapose.datasets.sim.route import SCAN_PERIOD
from hapose.geometry import inverse, make_se3, to_kitti_rows

# Calibration of KITTI odometry sequences 04-12 (camera intrinsics as published). Tr is that
# sequence group's Velodyne-to-camera-0 extrinsic, re-orthonormalised and written at full float64
# precision, so that inv(Tr) @ (Tr @ T @ inv(Tr)) @ Tr gives back T to rounding.
_P_ROWS = {
    "P0": "7.070912000000e+02 0.000000000000e+00 6.018873000000e+02 0.000000000000e+00 "
    "0.000000000000e+00 7.070912000000e+02 1.831104000000e+02 0.000000000000e+00 "
    "0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 0.000000000000e+00",
    "P1": "7.070912000000e+02 0.000000000000e+00 6.018873000000e+02 -3.798145000000e+02 "
    "0.000000000000e+00 7.070912000000e+02 1.831104000000e+02 0.000000000000e+00 "
    "0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 0.000000000000e+00",
    "P2": "7.070912000000e+02 0.000000000000e+00 6.018873000000e+02 4.688783000000e+01 "
    "0.000000000000e+00 7.070912000000e+02 1.831104000000e+02 1.178601000000e-01 "
    "0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 6.203223000000e-03",
    "P3": "7.070912000000e+02 0.000000000000e+00 6.018873000000e+02 -3.334597000000e+02 "
    "0.000000000000e+00 7.070912000000e+02 1.831104000000e+02 1.930130000000e+00 "
    "0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 3.318498000000e-03",
}
_TR_KITTI_04_12 = np.array(
    [
        [-1.857739385241e-03, -9.999659513510e-01, -8.039975204516e-03, -4.784029760483e-03],
        [-6.481465826011e-03, 8.051860151134e-03, -9.999466081774e-01, -7.337429464231e-02],
        [9.999773098287e-01, -1.805528627661e-03, -6.496203536139e-03, -3.339968064433e-01],
    ]
)


def _orthonormal_tr() -> np.ndarray:
    U, _, Vt = np.linalg.svd(_TR_KITTI_04_12[:, :3])
    T = make_se3(U @ Vt, _TR_KITTI_04_12[:, 3])
    # Round-trip through the text written to calib.txt so the file and this constant agree exactly.
    return make_se3(
        np.array([float(f"{v:.17e}") for v in T[:3, :3].ravel()]).reshape(3, 3),
        np.array([float(f"{v:.17e}") for v in T[:3, 3]]),
    )


T_CAM0_VELO = _orthonormal_tr()
"""``(4, 4)`` the ``Tr`` every simulated sequence is written with (LiDAR into camera 0)."""


def write_calib(path: Path, T_cam0_velo: np.ndarray = T_CAM0_VELO) -> None:
    """``calib.txt``: P0-P3 as KITTI's sequences 04-12 and ``Tr`` (``(4, 4)``, full float64 precision)."""
    lines = [f"{k}: {v}" for k, v in _P_ROWS.items()]
    lines.append("Tr: " + " ".join(f"{x:.17e}" for x in np.asarray(T_cam0_velo)[:3, :].ravel()))
    path.write_text("\n".join(lines) + "\n")


def write_times(path: Path, num_frames: int) -> None:
    """``times.txt``: one ``%e`` timestamp a scan at 10 Hz, from 0."""
    path.write_text("".join(f"{k * SCAN_PERIOD:e}\n" for k in range(num_frames)))


def write_poses(path: Path, poses_velo: np.ndarray, T_cam0_velo: np.ndarray = T_CAM0_VELO) -> None:
    """KITTI GT: line i is the top 3x4 of ``Tr @ T_velo_0_velo_i @ inv(Tr)``, row-major.

    Args:
        poses_velo: ``(F, 4, 4)`` LiDAR poses relative to the first (``poses_velo[0] = I``).
        T_cam0_velo: ``(4, 4)`` ``Tr``.
    """
    P = T_cam0_velo @ poses_velo @ inverse(T_cam0_velo)
    P[0] = np.eye(4)
    rows = to_kitti_rows(P)
    path.write_text("".join(" ".join(f"{x:.16e}" for x in row) + "\n" for row in rows))
