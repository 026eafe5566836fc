"""The chain of steps that turns one raw scan into one padded, normals-augmented store row."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from hapose.preprocess.config import PreprocessConfig
from hapose.preprocess.steps import (
    PLAUSIBLE_RANGE,
    correct_vertical_angle,
    crop_range,
    estimate_normals,
    fit_ground_plane,
    ground_seed,
    pad_points,
    plausible_rows,
    scan_seed,
    split_plane,
    voxel_downsample,
)

STEPS = ("crop", "correction", "voxel", "ground", "normals", "padding")


@dataclass
class ScanResult:
    """One preprocessed scan.

    Attributes:
        points: ``(P_max, 7)`` float32, :data:`~hapose.preprocess.steps.CHANNELS`, zero rows after
            ``num_points``.
        num_points: valid rows.
        ground_plane: ``(4,)`` the removed plane, NaN when none was accepted.
        ground_points: ``(ground.keep_points, 7)`` float32, the removed ground points with
            normals of their own (same channels, zero rows after ``ground_num_points``), or
            ``None`` when the config keeps none.
        ground_num_points: valid rows of ``ground_points``.
        seconds: wall time of each step (:data:`STEPS`).
        counts: points left after each stage: ``read``, ``finite`` (no NaN, inf or absurd value:
            :func:`~hapose.preprocess.steps.plausible_rows`; counted only for a scan that falls short),
            ``crop``, ``voxel`` and ``ground`` (when those steps run); :func:`too_few_points` reports
            them.
    """

    points: np.ndarray
    num_points: int
    ground_plane: np.ndarray
    ground_points: np.ndarray | None = None
    ground_num_points: int = 0
    seconds: dict[str, float] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)


def too_few_points(result: ScanResult, config: PreprocessConfig) -> str | None:
    """Why a preprocessed scan cannot be used (fewer than ``padding.min_points`` points, see
    :attr:`~hapose.preprocess.config.PaddingConfig.usable_points`), or ``None`` when it can.

    The reason says at which stage the points went: ``"keeps 0 points after preprocessing, fewer
    than padding.min_points 256 (all 120000 are NaN or inf)"``.
    """
    need = config.padding.usable_points
    if result.num_points >= need:
        return None
    c = result.counts
    if c.get("read") == 0:
        why = "the file holds no point"
    elif c.get("finite") == 0:
        why = f"all {c['read']} are NaN, inf or farther than {PLAUSIBLE_RANGE:g} m"
    elif c.get("crop") == 0:
        crop = config.crop
        why = (
            f"none of its {c['finite']} points lies in the crop range "
            f"{crop.min_range:g}-{'inf' if crop.max_range is None else f'{crop.max_range:g}'} m"
        )
    else:
        stages = [("read", "read"), ("crop", "after the crop"), ("voxel", "after the voxel grid"),
                  ("ground", "after ground removal")]
        why = ", ".join(f"{c[k]} {label}" for k, label in stages if k in c)
    n = result.num_points
    return f"keeps {n} point{'' if n == 1 else 's'} after preprocessing, fewer than padding.min_points {need} ({why})"


def preprocess_scan(raw: np.ndarray, frame_id: int, config: PreprocessConfig) -> ScanResult:
    """Run every configured step on one raw scan.

    Args:
        raw: ``(N, 4)`` float32 x y z reflectance in the LiDAR frame.
        frame_id: the scan's frame number; seeds RANSAC and the padding subsample.
        config: the preprocessing parameters.
    """
    seconds: dict[str, float] = {}
    t = time.perf_counter()

    def lap(name: str) -> None:
        nonlocal t
        now = time.perf_counter()
        seconds[name] = now - t
        t = now

    counts = {"read": len(raw)}
    pts = crop_range(raw, config.crop.min_range, config.crop.max_range)
    counts["crop"] = len(pts)
    lap("crop")
    if config.correction.kitti_vertical_angle:
        pts = correct_vertical_angle(pts, config.correction.angle_deg)
    lap("correction")
    if config.voxel.size is not None:
        pts = voxel_downsample(pts, config.voxel.size)
        counts["voxel"] = len(pts)
    lap("voxel")
    seed = scan_seed(frame_id, config.padding.seed)
    plane = None
    if config.ground.enabled:
        g = config.ground
        ransac_seed = int(seed.generate_state(1)[0] & 0x7FFFFFFF)
        plane = fit_ground_plane(
            pts,
            distance_threshold=g.distance_threshold,
            ransac_n=g.ransac_n,
            num_iterations=g.num_iterations,
            max_height=g.max_height,
            max_tilt_deg=g.max_tilt_deg,
            max_candidates=g.max_candidates,
            seed=ransac_seed,
        )
        pts, ground = split_plane(pts, plane, g.distance_threshold)
    counts["ground"] = len(pts)
    lap("ground")
    normals = config.normals
    pts = estimate_normals(pts, normals.radius, normals.max_nn, normals.method)
    ground_rows, ground_count = None, 0
    if config.ground.enabled and config.ground.keep_points:
        # the ground's normals among the ground alone, as the points' among the points
        on_plane = estimate_normals(ground, normals.radius, normals.max_nn, normals.method)
        ground_rows, ground_count = pad_points(on_plane, config.ground.keep_points, ground_seed(seed))
    lap("normals")
    padded, count = pad_points(pts, config.padding.max_points, seed)
    lap("padding")
    if count < config.padding.usable_points:  # for too_few_points' reason; not worth a pass otherwise
        counts["finite"] = int(plausible_rows(raw).sum())
    return ScanResult(
        points=padded,
        num_points=count,
        ground_plane=np.full(4, np.nan) if plane is None else plane,
        ground_points=ground_rows,
        ground_num_points=ground_count,
        seconds=seconds,
        counts=counts,
    )
