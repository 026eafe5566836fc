"""``hapose baseline``: run a classical baseline over KITTI drives and write what ``hapose predict``
writes, so ``hapose evaluate`` scores every method the same way.

Per sequence the baseline's LiDAR poses become ``OUT_DIR/XX.txt`` in KITTI format (``XX.tum`` in
TUM format; camera-0 frame through the sequence's ``T_cam0_velo``, identity first, written
atomically); ``OUT_DIR/run.json``
records the method, its resolved parameters, the sources and the timings, with
``sequences.XX.seconds_per_window`` as ``hapose predict`` has it. Every scan is read once before
the registration: a broken file, or a scan with fewer than
:data:`~hapose.baselines.base.MIN_USABLE_POINTS` points the method can register (all NaN, all
zeros, all out of its range), is one error line naming the file, or with ``skip_bad_scans`` left
out of the registration, its pose interpolated in time.
"""

from __future__ import annotations

import contextlib
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hapose.errors import ConfigError, CorruptScanError, HaposeError

logger = logging.getLogger(__name__)


@dataclass
class BaselineReport:
    """What a baseline run wrote and how fast.

    Attributes:
        method: the baseline's name.
        out_dir: where ``XX.txt`` (or ``XX.tum``) and ``run.json`` went.
        sequences: per sequence the figures of ``run.json``'s ``sequences``.
        paths: per sequence the trajectory file written.
        seconds: wall time of all sequences.
        scans: scans estimated.
        workers: processes open3d-multiway ran on; kiss-icp's threads (0: its own choice).
    """

    method: str
    out_dir: Path
    sequences: dict[str, dict] = field(default_factory=dict)
    paths: dict[str, Path] = field(default_factory=dict)
    seconds: float = 0.0
    scans: int = 0
    workers: int = 1

    @property
    def scans_per_second(self) -> float:
        return self.scans / self.seconds if self.seconds else 0.0


def check_options(voxel_size: float | None, window: int, workers: int | None) -> None:
    """The command-line options' rules, checked before anything is read.

    Raises:
        ConfigError: one line naming the option, the rule and a valid value.
    """
    if voxel_size is not None and not (np.isfinite(voxel_size) and voxel_size > 0):
        raise ConfigError(
            f"--voxel-size {voxel_size:g}: a voxel edge must be a positive length in metres "
            "(open3d-multiway's default is 0.05, kiss-icp's max_range / 100 = 1.0)"
        )
    if window < 2:
        raise ConfigError(f"--window {window}: a window needs at least 2 scans (the seed paper's is 10)")
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers {workers}: use at least 1 process")


def run_baseline(
    method: str,
    kitti_root: str | Path,
    out_dir: str | Path,
    *,
    sequences: list[str] | str | None = None,
    window: int = 10,
    voxel_size: float | None = None,
    workers: int | None = None,
    deskew: bool | None = None,
    kitti_correction: bool | None = None,
    skip_bad_scans: bool = False,
    client=None,
    scheduler: str | None = None,
    progress: bool = True,
    pose_format: str = "kitti",
    drive_options: dict | None = None,
) -> BaselineReport:
    """Run baseline ``method`` on a drive's sequences and write their trajectories.

    Args:
        method: ``open3d-multiway`` or ``kiss-icp``.
        kitti_root: the KITTI odometry root, or a drive of another format (a folder of scans, a
            ROS bag: :func:`hapose.datasets.open_drive`, with ``drive_options``).
        out_dir: where ``XX.txt`` (or ``XX.tum``) and ``run.json`` go.
        sequences: names or a selection (``"00,07"``); default every sequence found.
        window: W, scans per window (open3d-multiway's windows; for kiss-icp only the unit of
            time per window).
        voxel_size: the method's voxel (m); ``None`` keeps its default (open3d-multiway 0.05,
            kiss-icp max_range / 100).
        workers: processes for open3d-multiway's pairs (a local dask cluster when above 1;
            default all cores), kiss-icp's threads (default: kiss-icp decides).
        deskew: kiss-icp's deskewing (default off); refused for open3d-multiway.
        kitti_correction: KITTI's vertical-angle fix (default: on for kiss-icp on KITTI's own
            layout, off for open3d-multiway, as the seed paper ran it, and for any other format).
        skip_bad_scans: leave broken scans out and interpolate their poses instead of failing.
        client: an existing dask client for open3d-multiway (``workers`` is then ignored).
        scheduler: open3d-multiway: the address (``tcp://HOST:PORT``) of an existing
            dask.distributed cluster to run the pairs on instead of local processes; its workers
            read the drive at the same path.
        progress: show progress bars.
        pose_format: ``kitti`` (``XX.txt``) or ``tum`` (``XX.tum``, with ``times.txt``'s
            timestamps); the same poses either way.
        drive_options: :func:`~hapose.datasets.open_drive`'s ``format``, ``name``, ``topic``,
            ``timestamps`` and ``gt`` for a drive that is not a KITTI root.

    Raises:
        ConfigError: an unknown method or format, or an invalid option (a ``scheduler`` where no
            dask scheduler answers).
        DatasetNotFoundError, InvalidDatasetError: a bad drive (see :func:`hapose.datasets.open_drive`).
        CorruptScanError: without ``skip_bad_scans``, a scan that cannot be read or has fewer
            than :data:`~hapose.baselines.base.MIN_USABLE_POINTS` usable points (one line naming
            the file).
    """
    from hapose.baselines import (
        SubsetScans,
        baseline_config,
        check_baseline_name,
        make_baseline,
    )
    from hapose.datasets import open_drive
    from hapose.pipelines.cluster import check_scheduler, dask_client, default_workers
    from hapose.trajectories import TrajectoryRun
    from hapose.trajectories.files import check_format

    check_baseline_name(method)
    check_options(voxel_size, window, workers)
    check_format(pose_format)
    if method == "open3d-multiway" and deskew:
        raise ConfigError("--deskew: open3d-multiway registers scans as they are; deskewing is a kiss-icp option")
    if method == "kiss-icp" and scheduler:
        raise ConfigError(
            "--scheduler: kiss-icp runs in this process, one scan after the other; a dask cluster runs "
            "open3d-multiway's pairs (drop --scheduler, or use --workers for kiss-icp's threads)"
        )
    if scheduler and client is None:
        check_scheduler(scheduler)
    seqs = open_drive(kitti_root, sequences=sequences, skip_bad_scans=skip_bad_scans, **(drive_options or {}))
    if kitti_correction is None and not all(seq.kitti_correction for seq in seqs):
        kitti_correction = False  # KITTI's fix belongs to KITTI's own data (docs/drives.md)
    if method == "kiss-icp":
        config = baseline_config(method, voxel_size=voxel_size, window=window, deskew=deskew,
                                 kitti_correction=kitti_correction, max_num_threads=workers)
        n_workers = workers or 0  # 0: kiss-icp chooses its threads
    else:
        config = baseline_config(method, voxel_size=voxel_size, window=window, kitti_correction=kitti_correction)
        n_workers = workers or default_workers()
    bad = {seq.name: unusable_scans(seq, method, config, skip_bad_scans, progress) for seq in seqs}
    for seq in seqs:
        if len(seq) - len(bad[seq.name]) < 2:
            raise HaposeError(
                f"sequence {seq.name} in {kitti_root} has {len(seq) - len(bad[seq.name])} readable scans; "
                "a trajectory needs at least 2"
            )

    run = TrajectoryRun(out_dir, method, pose_format)
    report = BaselineReport(method=method, out_dir=run.out_dir, workers=n_workers)
    t_all = time.perf_counter()
    with contextlib.ExitStack() as stack:
        dclient = None
        if method == "open3d-multiway" and (client is not None or scheduler or n_workers > 1):
            dclient = client if client is not None else stack.enter_context(
                dask_client(workers=n_workers, scheduler=scheduler))
            report.workers = len(dclient.scheduler_info(n_workers=-1).get("workers", {})) or n_workers
        baseline = make_baseline(method, config, client=dclient)
        for seq in seqs:
            valid = np.ones(len(seq), dtype=bool)
            valid[list(bad[seq.name])] = False
            source = seq if valid.all() else SubsetScans(seq, tuple(int(i) for i in np.flatnonzero(valid)))
            result = baseline.estimate(source, progress=progress, desc=f"{method} {seq.name}")
            run.write_sequence(seq.name, result.poses_velo, valid, seq.timestamps, seq.T_cam0_velo, {
                "num_scans": len(seq),
                "windows": result.windows,
                "missing_frames": [int(seq.frame_ids[i]) for i in sorted(bad[seq.name])],
                "seconds": result.seconds,
                "seconds_per_window": result.seconds_per_window,
                "worker_seconds_per_window": result.worker_seconds_per_window,
                "scans_per_second": len(seq) / result.seconds if result.seconds else 0.0,
                "source_fingerprint": seq.fingerprint,
                **result.details,
            })
            logger.info("sequence %s: %d scans in %.1f s", seq.name, len(seq), result.seconds)
        version = baseline.version()
    report.seconds = time.perf_counter() - t_all
    report.sequences, report.paths, report.scans = run.sequences, run.paths, run.scans
    run.finish(
        parameters={**config.model_dump(mode="json"), "workers": report.workers},
        sources={"method_version": version, "kitti_root": str(kitti_root),
                 **({"drive_format": seqs[0].source} if seqs[0].source != "kitti-odometry" else {})},
        seconds=report.seconds,
        notes={"timing": "seconds_per_window: wall time of the estimate (scans read, prepared and registered) "
                         "over the windows of W scans sharing one scan that tile the sequence; "
                         "worker_seconds_per_window: the same on one core (summed work items)"},
    )
    return report


def unusable_scans(seq, method: str, config, skip_bad_scans: bool, progress: bool = False) -> dict[int, str]:
    """The scans of a drive's sequence that baseline ``method`` cannot register, each read once:
    the broken files found when the drive was opened, files that do not read, and scans with fewer
    than :data:`~hapose.baselines.base.MIN_USABLE_POINTS` points within ``config.usable_range``.

    Args:
        seq: a sequence of :func:`hapose.datasets.open_drive`.
        method: the baseline's name (for messages).
        config: its config (its ``usable_range``).
        skip_bad_scans: leave such scans out (a warning each) rather than fail on the first.
        progress: show a progress bar.

    Returns:
        0-based index -> why (one line naming the file).

    Raises:
        CorruptScanError: without ``skip_bad_scans``, the first such scan: one line naming the
            file, why, and what to do.
    """
    from tqdm.auto import tqdm

    from hapose.baselines.base import unusable_reason
    from hapose.datasets.kitti import KittiSequence
    from hapose.pipelines.preprocess import UNUSABLE_ADVICE, UNUSABLE_ADVICE_OTHER

    bad = dict(seq.bad_scans)
    for i in tqdm(range(len(seq)), desc=f"check {seq.name}", unit="scan", disable=not progress, leave=False):
        if i in bad:
            continue
        try:
            points = seq.load_scan(i)
        except CorruptScanError as exc:
            if not skip_bad_scans:
                raise
            reason = str(exc).split("; ")[0]  # without its advice, as a broken file found on opening
        else:
            problem = unusable_reason(points, config.usable_range, method)
            if problem is None:
                continue
            reason = f"{seq.scan_origin(i)} {problem}"
            if not skip_bad_scans:
                advice = UNUSABLE_ADVICE if isinstance(seq, KittiSequence) else UNUSABLE_ADVICE_OTHER
                raise CorruptScanError(f"{reason}; {advice}")
        logger.warning("skipping bad scan: %s", reason)
        bad[i] = reason
    return bad
