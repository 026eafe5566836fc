"""The evaluation protocols' window choice, and per-window errors over a sequence."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hapose.eval.metrics import rotation_angle, window_ape
from hapose.geometry import relative_to_first, velo_to_kitti_camera

#: A window "turns" when its last scan is turned by more than this from its first (rad).
TURN_THRESHOLD = 0.05


def evenly_spaced_windows(num_scans: int, window: int, count: int) -> list[int]:
    """``count`` window starts spread evenly over a sequence (fewer when it is short); deterministic."""
    last = num_scans - window
    if last < 0:
        return []
    if count <= 1 or last == 0:
        return [0]
    n = min(count, last + 1)
    return sorted({int(round(x)) for x in np.linspace(0, last, n)})


def is_turning(T_first_k: np.ndarray) -> bool:
    """Whether a window's GT ``(W, 4, 4)`` turns: its last scan rotated by more than
    :data:`TURN_THRESHOLD` from its first."""
    return bool(rotation_angle(relative_to_first(T_first_k)[-1, :3, :3]) > TURN_THRESHOLD)


@dataclass(frozen=True)
class WindowError:
    """One evaluation window's APE (m, rad), whether its GT goes straight, and the identity
    guess's rotation APE there (what a method must beat on a straight window)."""

    ape_t: float
    ape_r: float
    straight: bool
    identity_r: float


def window_errors(est_velo: np.ndarray, gt_velo: np.ndarray, T_cam0_velo: np.ndarray, window: int,
                  count: int = 100) -> list[WindowError]:
    """The errors of ``count`` evenly spaced windows of ``window`` scans (fewer when short), in
    KITTI's camera-0 frame as ``hapose evaluate`` scores them.

    Args:
        est_velo, gt_velo: ``(F, 4, 4)`` ``T_velo0_veloi`` of the same scans.
        T_cam0_velo: the sequence's extrinsic.
    """
    est, gt = velo_to_kitti_camera(est_velo, T_cam0_velo), velo_to_kitti_camera(gt_velo, T_cam0_velo)
    w = min(window, len(gt))
    out = []
    for s in evenly_spaced_windows(len(gt), w, count):
        g = gt[s : s + w]
        t, r = window_ape(est[s : s + w], g)
        out.append(WindowError(t, r, not is_turning(g), window_ape(np.tile(np.eye(4), (w, 1, 1)), g)[1]))
    return out

