"""One sequence's evaluation under the two protocols, as plain result objects.

- ``windows`` (the seed paper's): K windows of W scans spread evenly over the sequence, both
  trajectories re-anchored at each window's first scan, APE RMSE of translation (m) and rotation
  angle (rad) per window, and their means over the windows.
- ``sequence``: whole-trajectory APE anchored at the first scan and after an SE(3) Umeyama
  alignment, RPE between consecutive scans, and the KITTI devkit's t_rel / r_rel.

Everything here is pure: arrays in, dataclasses out. Reading files, writing JSON and plots is
:mod:`hapose.pipelines.evaluate`'s job.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hapose.errors import ConfigError
from hapose.eval.align import align_origin, align_umeyama
from hapose.eval.metrics import (
    ErrorStats,
    SegmentErrors,
    ape_errors,
    kitti_segment_errors,
    rpe_errors,
    trajectory_distances,
    window_ape,
)
from hapose.eval.protocol import evenly_spaced_windows

PROTOCOLS: tuple[str, ...] = ("windows", "sequence", "all")


def check_protocol(protocol: str, window: int = 10, num_windows: int = 100) -> None:
    """Validate the protocol options before any work.

    Raises:
        ConfigError: an unknown protocol, a window of fewer than 2 scans or fewer than 1 window.
    """
    if protocol not in PROTOCOLS:
        raise ConfigError(f"protocol {protocol!r} is unknown; use one of {', '.join(PROTOCOLS)}")
    if window < 2:
        raise ConfigError(
            f"--window {window}: a window needs at least 2 scans (the first one's error is 0 by construction)"
        )
    if num_windows < 1:
        raise ConfigError(f"--num-windows {num_windows}: ask for at least 1 window")


@dataclass(frozen=True)
class PoseErrorStats:
    """Translation (m) and rotation-angle (rad) statistics of one error series."""

    translation_m: ErrorStats
    rotation_rad: ErrorStats

    @classmethod
    def of(cls, t_err: np.ndarray, r_err: np.ndarray) -> PoseErrorStats:
        return cls(ErrorStats.of(t_err), ErrorStats.of(r_err))

    def to_dict(self) -> dict:
        return {
            "translation_m": self.translation_m.to_dict(),
            "rotation_rad": self.rotation_rad.to_dict(),
            "rotation_deg": self.rotation_rad.scaled(180.0 / math.pi).to_dict(),
        }


@dataclass(frozen=True)
class WindowEvaluation:
    """The window protocol's per-window APE RMSEs.

    Attributes:
        window: scans per window.
        requested: windows asked for (``--num-windows``).
        starts: first scan of each window evaluated (fewer than ``requested`` on short sequences).
        translation_m: ``(K,)`` translation APE RMSE per window (m).
        rotation_rad: ``(K,)`` rotation-angle APE RMSE per window (rad).
    """

    window: int
    requested: int
    starts: list[int]
    translation_m: np.ndarray
    rotation_rad: np.ndarray

    @property
    def count(self) -> int:
        return len(self.starts)

    @property
    def mean_translation_m(self) -> float | None:
        return float(np.mean(self.translation_m)) if self.count else None

    @property
    def mean_rotation_rad(self) -> float | None:
        return float(np.mean(self.rotation_rad)) if self.count else None

    def to_dict(self) -> dict:
        return {
            "window": self.window,
            "requested": self.requested,
            "count": self.count,
            "mean_translation_m": self.mean_translation_m,
            "mean_rotation_rad": self.mean_rotation_rad,
            "per_window": [
                {"start": s, "translation_m": float(t), "rotation_rad": float(r)}
                for s, t, r in zip(self.starts, self.translation_m, self.rotation_rad)
            ],
        }


@dataclass(frozen=True)
class KittiRelativeErrors:
    """The KITTI devkit's t_rel (%) and r_rel (deg/100 m), ``None`` when no segment fits."""

    segments: SegmentErrors

    @property
    def t_rel_percent(self) -> float | None:
        return self.segments.t_rel_percent

    @property
    def r_rel_deg_per_100m(self) -> float | None:
        return self.segments.r_rel_deg_per_100m

    def to_dict(self) -> dict:
        per_length = {}
        for L in np.unique(self.segments.length):
            sel = self.segments.length == L
            per_length[f"{L:g}"] = {
                "segments": int(sel.sum()),
                "t_rel_percent": float(np.mean(self.segments.t_err[sel]) * 100.0),
                "r_rel_deg_per_100m": float(np.degrees(np.mean(self.segments.r_err[sel])) * 100.0),
            }
        return {
            "t_rel_percent": self.t_rel_percent,
            "r_rel_deg_per_100m": self.r_rel_deg_per_100m,
            "segments": len(self.segments),
            "per_length": per_length,
        }


@dataclass
class SequenceEvaluation:
    """Everything measured on one sequence.

    Attributes:
        name: the sequence, e.g. ``"00"``.
        num_scans: poses in each trajectory.
        length_m: GT path length (m).
        windows: the window protocol's result (``None`` when not asked).
        ape_anchored: whole-trajectory APE after :func:`~hapose.eval.align.align_origin`.
        ape_aligned: APE after an SE(3) Umeyama alignment (``None`` if not asked or degenerate).
        T_align: ``(4, 4)`` the Umeyama transform ``T_gtworld_estworld`` (``None`` likewise).
        rpe: RPE between consecutive scans (``None`` if not asked or a single scan).
        kitti: the devkit's t_rel / r_rel (``None`` when not asked).
        seconds_per_window: time per window read from the estimate's ``run.json`` (``hapose
            predict``: inference; ``hapose baseline``: the whole estimate, see docs/baselines.md).
        gt_path, est_path: the files read (empty when built from arrays).
        notes: what could not be evaluated and why, one line each.
        per_scan: arrays for plots, not serialised: ``gt_xyz``, ``est_anchored_xyz``
            (``(F, 3)``, GT world frame), ``ape_t_m``, ``ape_r_rad`` (``(F,)``, anchored), and
            with the sequence protocol ``est_aligned_xyz``, ``ape_aligned_t_m``,
            ``ape_aligned_r_rad``, ``rpe_t_m``, ``rpe_r_rad``.
    """

    name: str
    num_scans: int
    length_m: float
    windows: WindowEvaluation | None = None
    ape_anchored: PoseErrorStats | None = None
    ape_aligned: PoseErrorStats | None = None
    T_align: np.ndarray | None = None
    rpe: PoseErrorStats | None = None
    kitti: KittiRelativeErrors | None = None
    seconds_per_window: float | None = None
    gt_path: str = ""
    est_path: str = ""
    notes: list[str] = field(default_factory=list)
    per_scan: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    def to_dict(self) -> dict:
        def opt(x):
            return None if x is None else x.to_dict()

        return {
            "name": self.name,
            "num_scans": self.num_scans,
            "length_m": self.length_m,
            "gt_path": self.gt_path,
            "est_path": self.est_path,
            "windows": opt(self.windows),
            "ape_anchored": opt(self.ape_anchored),
            "ape_aligned": opt(self.ape_aligned),
            "T_align": None if self.T_align is None else np.asarray(self.T_align).tolist(),
            "rpe": opt(self.rpe),
            "kitti": opt(self.kitti),
            "seconds_per_window": self.seconds_per_window,
            "notes": list(self.notes),
        }


def evaluate_windows(est: np.ndarray, gt: np.ndarray, window: int = 10, num_windows: int = 100) -> WindowEvaluation:
    """The seed paper's window protocol on one sequence.

    Args:
        est: ``(F, 4, 4)`` estimated poses (any world frame; each window is re-anchored).
        gt: ``(F, 4, 4)`` GT poses.
        window: scans per window ``W``.
        num_windows: windows ``K`` asked; starts from
            :func:`~hapose.eval.protocol.evenly_spaced_windows` (fewer when the sequence is short,
            none when it is shorter than one window).

    Returns:
        The per-window APE RMSEs (translation m, rotation rad).
    """
    starts = evenly_spaced_windows(len(gt), window, num_windows)
    t = np.zeros(len(starts))
    r = np.zeros(len(starts))
    for k, s in enumerate(starts):
        t[k], r[k] = window_ape(est[s : s + window], gt[s : s + window])
    return WindowEvaluation(window=window, requested=num_windows, starts=starts, translation_m=t, rotation_rad=r)


def evaluate_sequence(
    name: str,
    gt: np.ndarray,
    est: np.ndarray,
    protocol: str = "windows",
    window: int = 10,
    num_windows: int = 100,
) -> SequenceEvaluation:
    """Evaluate one estimated trajectory against its GT.

    Args:
        name: sequence name, for the result and its notes.
        gt: ``(F, 4, 4)`` GT poses ``T_world_i`` (KITTI: camera-0 frame, as written).
        est: ``(F, 4, 4)`` estimated poses, same frame convention, any world origin.
        protocol: ``"windows"``, ``"sequence"`` or ``"all"``.
        window, num_windows: the window protocol's ``W`` and ``K``.

    Returns:
        The result; per-scan anchored APE is always filled in (for plots).

    Raises:
        ConfigError: bad protocol options.
        ValueError: ``gt`` and ``est`` differ in shape (callers check lengths with file names).
    """
    check_protocol(protocol, window, num_windows)
    gt = np.asarray(gt, dtype=np.float64)
    est = np.asarray(est, dtype=np.float64)
    if gt.shape != est.shape or gt.ndim != 3 or gt.shape[1:] != (4, 4):
        raise ValueError(f"sequence {name}: GT {gt.shape} and estimate {est.shape} must both be (F, 4, 4)")
    F = len(gt)
    res = SequenceEvaluation(name=name, num_scans=F, length_m=float(trajectory_distances(gt)[-1]))

    est_anchored = align_origin(est, gt)
    t_a, r_a = ape_errors(est_anchored, gt)
    res.per_scan.update(gt_xyz=gt[:, :3, 3], est_anchored_xyz=est_anchored[:, :3, 3], ape_t_m=t_a, ape_r_rad=r_a)

    if protocol in ("windows", "all"):
        res.windows = evaluate_windows(est, gt, window, num_windows)
        if res.windows.count == 0:
            res.notes.append(f"sequence {name}: {F} scans, fewer than one window of {window}; no window evaluated")
        elif res.windows.count < num_windows:
            res.notes.append(
                f"sequence {name}: {res.windows.count} windows of {window} scans fit in {F} scans ({num_windows} asked)"
            )

    if protocol in ("sequence", "all"):
        res.ape_anchored = PoseErrorStats.of(t_a, r_a)
        try:
            est_aligned, res.T_align = align_umeyama(est, gt)
        except ValueError:
            res.notes.append(
                f"sequence {name}: GT and estimate positions span fewer than two directions; "
                "no Umeyama alignment (its rotation is not unique)"
            )
        else:
            t_u, r_u = ape_errors(est_aligned, gt)
            res.ape_aligned = PoseErrorStats.of(t_u, r_u)
            res.per_scan.update(est_aligned_xyz=est_aligned[:, :3, 3], ape_aligned_t_m=t_u, ape_aligned_r_rad=r_u)
        if F >= 2:
            t_r, r_r = rpe_errors(est, gt, delta=1)
            res.rpe = PoseErrorStats.of(t_r, r_r)
            res.per_scan.update(rpe_t_m=t_r, rpe_r_rad=r_r)
        else:
            res.notes.append(f"sequence {name}: a single scan; no RPE")
        res.kitti = KittiRelativeErrors(kitti_segment_errors(est, gt))
        if not len(res.kitti.segments):
            res.notes.append(
                f"sequence {name}: GT path of {res.length_m:.1f} m is shorter than the shortest KITTI segment "
                "(100 m); no t_rel / r_rel"
            )
    return res


@dataclass
class EvaluationReport:
    """What ``hapose evaluate`` measured: one :class:`SequenceEvaluation` per sequence.

    Attributes:
        gt_dir, est_dir: the folders read (``gt_dir`` after resolving a KITTI root's ``poses/``).
        protocol, window, num_windows: the options used.
        sequences: the per-sequence results, in sequence order.
        json_path: where the JSON went, if asked.
        plot_paths: the PNGs written, if asked.
        method: the method that wrote the estimates, from their ``run.json`` (``None`` if unknown).
        method_parameters: that run's parameters, likewise (empty if unknown).
    """

    gt_dir: str
    est_dir: str
    protocol: str
    window: int
    num_windows: int
    sequences: list[SequenceEvaluation] = field(default_factory=list)
    method: str | None = None
    method_parameters: dict = field(default_factory=dict)
    json_path: str | None = None
    plot_paths: list[str] = field(default_factory=list)

    @property
    def notes(self) -> list[str]:
        return [n for s in self.sequences for n in s.notes]

    def summary(self) -> dict:
        """Figures pooled over all sequences: window means over every window, devkit t_rel /
        r_rel over every segment (the devkit's own averaging); ``None`` where nothing was measured."""
        out: dict = {}
        wins = [s.windows for s in self.sequences if s.windows is not None and s.windows.count]
        if self.protocol in ("windows", "all"):
            out["windows"] = sum(w.count for w in wins)
            out["mean_translation_m"] = (
                float(np.mean(np.concatenate([w.translation_m for w in wins]))) if wins else None
            )
            out["mean_rotation_rad"] = float(np.mean(np.concatenate([w.rotation_rad for w in wins]))) if wins else None
        if self.protocol in ("sequence", "all"):
            pooled = SegmentErrors.concatenate([s.kitti.segments for s in self.sequences if s.kitti is not None])
            out["segments"] = len(pooled)
            out["t_rel_percent"] = pooled.t_rel_percent
            out["r_rel_deg_per_100m"] = pooled.r_rel_deg_per_100m
        return out

    def to_dict(self) -> dict:
        return {
            "gt_dir": self.gt_dir,
            "est_dir": self.est_dir,
            "method": self.method,
            "method_parameters": dict(self.method_parameters),
            "protocol": self.protocol,
            "window": self.window,
            "num_windows": self.num_windows,
            "frame": "poses as written (KITTI: T_world_cam0_i, camera 0: x right, y down, z forward)",
            "units": {"translation": "m", "rotation": "rad (and deg where named)", "t_rel": "%", "r_rel": "deg/100 m"},
            "sequences": [s.to_dict() for s in self.sequences],
            "summary": self.summary(),
            "plots": list(self.plot_paths),
        }
