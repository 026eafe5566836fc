"""Per-scan quality of a refined trajectory, for the user who must decide what to trust.

Scan ``k > 0`` is described by the registration of its consecutive pair ``(k - 1, k)``, the edge
that carries the drive to it; scan 0 is the drive's origin and has none. :data:`COLUMNS` names and
documents the columns ``XX.quality.csv`` holds (docs/prediction.md), one row a scan.

The weakest direction is that of the smallest eigenvalue of the registration's per-point
translation information, the mean of ``n n^T`` over the matched normals: its three eigenvalues sum
to 1, a scene that constrains every direction alike gives 1/3 each, and a corridor gives about 0
along the street, where ICP is free to slide.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from hapose.registration.guesses import StepChoice

#: The columns of a quality table, in order, and what each holds.
COLUMNS: dict[str, str] = {
    "frame": "the scan's frame number (KITTI's file number)",
    "guess": "the guess its registration kept: network, constant-velocity or identity (poses: a given "
             "trajectory's step); origin for the first scan; none where no scan was read (missing, damaged)",
    "registered": "1 when a guess registered (ICP accepted it), 0 where the drive went on with the best guess",
    "fitness": "share of the scan's points matched in the scan before it",
    "rmse_m": "inlier RMSE of those matches, m",
    "correspondences": "number of those matches",
    "weakest": "smallest eigenvalue of the per-point translation information, 0 to 1/3 (0: a free direction)",
    "weak_x": "the weakest direction, x component (unit vector, sign arbitrary), in the LiDAR frame of the scan "
              "before it, whose normals were matched",
    "weak_y": "its y component",
    "weak_z": "its z component",
    "weak": "1 when the scan is weakly registered: not registered, or weakest under the threshold",
    "loop": "1 when the scan is part of an accepted loop closure",
}


def weakest_direction(information: np.ndarray) -> tuple[float, np.ndarray]:
    """``(eigenvalue, unit vector)`` of the smallest eigenvalue of a registration's per-point
    translation information (the lower right 3 x 3 block of :func:`.icp.plane_information`)."""
    w, v = np.linalg.eigh(np.asarray(information, dtype=np.float64)[3:, 3:])
    return float(max(w[0], 0.0)), v[:, 0]


def scan_quality(steps: Sequence[StepChoice], num_scans: int, weak_eigenvalue: float,
                 loop_scans: Iterable[int] = ()) -> dict[str, np.ndarray]:
    """The quality table of a refined drive's ``num_scans`` scans, numbered 0.. (``frame`` is that
    number: the caller maps it to the store's frames).

    Args:
        steps: per consecutive pair ``(k - 1, k)`` the registration kept (``RefineResult.steps``).
        weak_eigenvalue: a registered scan whose weakest eigenvalue is under this is weak.
        loop_scans: the scans that are part of an accepted loop.

    Returns:
        :data:`COLUMNS` as arrays of length ``num_scans``.
    """
    n = int(num_scans)
    out: dict[str, np.ndarray] = {
        "frame": np.arange(n), "guess": np.array(["origin"] * n, dtype=object),
        "registered": np.zeros(n, dtype=np.int64), "fitness": np.full(n, np.nan), "rmse_m": np.full(n, np.nan),
        "correspondences": np.zeros(n, dtype=np.int64), "weakest": np.full(n, np.nan),
        "weak_x": np.full(n, np.nan), "weak_y": np.full(n, np.nan), "weak_z": np.full(n, np.nan),
        "weak": np.zeros(n, dtype=np.int64), "loop": np.zeros(n, dtype=np.int64),
    }
    if n:
        out["registered"][0] = 1
    for c in steps:
        k, p = c.pair.j, c.pair
        out["guess"][k] = c.guess
        out["registered"][k] = int(p.accepted)
        out["fitness"][k], out["rmse_m"][k], out["correspondences"][k] = p.fitness, p.rmse, p.correspondences
        if p.correspondences:
            w, v = weakest_direction(p.information)
            out["weakest"][k] = w
            out["weak_x"][k], out["weak_y"][k], out["weak_z"][k] = v
        out["weak"][k] = int(not p.accepted or not out["weakest"][k] >= weak_eigenvalue)
    for k in loop_scans:
        out["loop"][int(k)] = 1
    return out


def weak_scans(quality: dict[str, np.ndarray]) -> list[int]:
    """The frames of the weakly registered scans of a quality table."""
    return [int(f) for f in np.asarray(quality["frame"])[np.asarray(quality["weak"]) == 1]]


def ranges(frames: Sequence[int]) -> str:
    """Frames as runs, for one line: ``[3, 4, 5, 9]`` -> ``3-5, 9``."""
    out: list[str] = []
    fs = sorted(int(f) for f in frames)
    k = 0
    while k < len(fs):
        e = k
        while e + 1 < len(fs) and fs[e + 1] == fs[e] + 1:
            e += 1
        out.append(str(fs[k]) if e == k else f"{fs[k]}-{fs[e]}")
        k = e + 1
    return ", ".join(out)


def sequence_quality(quality: dict[str, np.ndarray], valid: np.ndarray, frame_ids: np.ndarray) -> dict[str, np.ndarray]:
    """The quality table of the valid scans (numbered 0..) as one of the whole sequence: a row per
    scan, ``frame`` its frame number, and the scans that were not read (missing from the store,
    damaged; their poses are interpolated) with guess ``none``, unregistered and weak.

    Args:
        quality: :func:`scan_quality`'s table of the ``valid.sum()`` valid scans.
        valid: ``(F,)`` bool, the scans that took part.
        frame_ids: ``(F,)`` the sequence's frame numbers.
    """
    valid = np.asarray(valid, dtype=bool)
    F = len(valid)
    out = {}
    for name, col in quality.items():
        col = np.asarray(col)
        if col.dtype == object:
            full = np.array(["none"] * F, dtype=object)
        elif np.issubdtype(col.dtype, np.floating):
            full = np.full(F, np.nan)
        else:
            full = np.zeros(F, dtype=col.dtype)
        full[valid] = col
        out[name] = full
    out["frame"] = np.asarray(frame_ids).astype(np.int64)
    out["weak"][~valid] = 1
    return out
