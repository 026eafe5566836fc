"""``hapose preprocess``: drives (KITTI, point cloud folders, ROS bags) -> the zarr store, in
parallel with dask.

One dask task per scan (read, run the steps) and one task per shard that writes the shard's scans
once they are all computed; the driver only plans, tracks progress and marks sequences complete.
KITTI scans are read by the workers; the scans of other formats are read by the driver, in order
(a bag reads sequentially), and handed to the workers a few shards ahead of the writes, so memory
stays bounded on a drive of any length. The store's bytes do not depend on the number of workers or on the order in
which tasks finish: every random choice is seeded by the scan's frame id.

A scan left with fewer than ``padding.min_points`` points is an error, or with ``skip_bad_scans``
a missing scan whose reason the sequence's ``missing_reasons`` keeps. Ctrl-C stops the workers
quietly (they start with SIGINT blocked; the driver shuts the cluster down) and leaves a
resumable store.
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

from hapose.datasets import open_drive
from hapose.datasets.kitti import KittiSequence, read_scan_file
from hapose.errors import CorruptScanError
from hapose.pipelines.cluster import check_scheduler, dask_client
from hapose.preprocess.config import PreprocessConfig
from hapose.preprocess.scan import STEPS, ScanResult, preprocess_scan, too_few_points
from hapose.store import SequenceMeta, StoreWriter, write_shard
from hapose.store.schema import shard_bounds

logger = logging.getLogger(__name__)


@dataclass
class PreprocessReport:
    """What a preprocess run did.

    Attributes:
        store: the store location.
        sequences: per sequence, ``{"num_scans", "scans_written", "status"}`` with status one of
            ``written``, ``resumed``, ``skipped`` (already complete).
        scans_written: scans computed and written in this run.
        workers: dask workers used (0 when nothing was left to do).
        startup_seconds: time to start or reach the dask cluster.
        seconds: wall time of the parallel work (planning and startup excluded).
        step_seconds: summed wall time of each preprocessing step over the scans written.
    """

    store: str
    sequences: dict[str, dict] = field(default_factory=dict)
    scans_written: int = 0
    workers: int = 0
    startup_seconds: float = 0.0
    seconds: float = 0.0
    step_seconds: dict[str, float] = field(default_factory=dict)

    @property
    def scans_per_second(self) -> float:
        return self.scans_written / self.seconds if self.seconds > 0 else 0.0


UNUSABLE_ADVICE = "check the scan against the KITTI archive, or pass --skip-bad-scans to record it as missing"
#: The same for a drive of another format (:mod:`hapose.datasets.formats`).
UNUSABLE_ADVICE_OTHER = "check the scan in its drive, or pass --skip-bad-scans to record it as missing"


@dataclass(frozen=True)
class UnusableScan:
    """What a scan task returns for a scan left with too few points: the reason, one line naming
    the file."""

    reason: str


def process_scan(path: str, frame_id: int, config: PreprocessConfig) -> ScanResult | UnusableScan:
    """Worker task: read one scan through pykitti and preprocess it; a scan left with fewer than
    ``padding.min_points`` points (:func:`~hapose.preprocess.scan.too_few_points`) gives an
    :class:`UnusableScan`.

    Open3D parallelises with TBB, which ignores ``OMP_NUM_THREADS``; the parallelism here comes
    from the dask workers, so each task keeps Open3D to one thread instead of oversubscribing.
    """
    return process_points(read_scan_file(path), path, frame_id, config)


def process_points(raw, origin: str, frame_id: int, config: PreprocessConfig) -> ScanResult | UnusableScan:
    """Worker task: preprocess one scan read by the driver, ``(N, 4)`` float32 x y z reflectance
    (``origin`` names it in messages); see :func:`process_scan`."""
    import open3d as o3d

    o3d.utility.set_max_threads(1)
    result = preprocess_scan(raw, frame_id, config)
    problem = too_few_points(result, config)
    return result if problem is None else UnusableScan(f"{origin} {problem}")


@dataclass(frozen=True)
class ShardOutcome:
    """What a shard task reports: the summed step times of its scans, its unusable scans (0-based
    index in the sequence -> reason) and whether it was written."""

    seconds: dict[str, float]
    unusable: dict[int, str]
    written: bool


def store_shard(
    location: str,
    name: str,
    shard: int,
    scans_per_shard: int,
    num_scans: int,
    skip_bad_scans: bool,
    *results: ScanResult | UnusableScan | None,
    storage_options: dict | None = None,
) -> ShardOutcome:
    """Worker task: write one shard, an unusable scan as a missing one; with an unusable scan and
    not ``skip_bad_scans`` nothing is written (the driver reports it: an error raised here would
    be logged by every worker as well). ``storage_options``: the store URL's (each worker opens
    the store's filesystem itself)."""
    start, _ = shard_bounds(shard, num_scans, scans_per_shard)
    unusable = {start + j: r.reason for j, r in enumerate(results) if isinstance(r, UnusableScan)}
    if unusable and not skip_bad_scans:
        return ShardOutcome({}, unusable, written=False)
    scans = [r if isinstance(r, ScanResult) else None for r in results]
    write_shard(location, name, shard, scans_per_shard, num_scans, scans, storage_options=storage_options)
    totals = dict.fromkeys(STEPS, 0.0)
    for r in scans:
        if r is not None:
            for step, sec in r.seconds.items():
                totals[step] += sec
    return ShardOutcome(totals, unusable, written=True)


def _meta(seq, config: PreprocessConfig) -> SequenceMeta:
    return SequenceMeta(
        name=seq.name,
        frame_ids=seq.frame_ids,
        timestamps=seq.timestamps,
        T_cam0_velo=seq.T_cam0_velo,
        poses_velo=seq.poses_velo,
        source_fingerprint=seq.fingerprint,
        missing=tuple(sorted(seq.bad_scans)),
        missing_reasons=dict(seq.bad_scans),
        source=seq.source,
        assumed=dict(seq.assumed),
        kitti_vertical_angle=config.correction.kitti_vertical_angle and seq.kitti_correction,
    )


def sequence_config(seq, config: PreprocessConfig) -> PreprocessConfig:
    """The steps a sequence's scans go through: ``config``, without KITTI's vertical-angle fix
    for a drive that is not KITTI's own data (:attr:`hapose.datasets.DriveSequence.kitti_correction`)."""
    return config.for_drive(seq.kitti_correction)


def run_preprocess(
    drive: str | Path,
    store: str | Path,
    *,
    config: PreprocessConfig,
    sequences: list[str] | str | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    overwrite: bool = False,
    skip_bad_scans: bool = False,
    progress: bool = True,
    client=None,
    drive_options: dict | None = None,
    storage_options: dict | None = None,
) -> PreprocessReport:
    """Preprocess a drive's sequences into a store, resuming whatever an earlier run left unfinished.

    Args:
        drive: a KITTI odometry root, or a drive of another format (:func:`hapose.datasets.open_drive`).
        store: the store path or fsspec URL.
        config: the preprocessing parameters; a store keeps the one it was created with.
        sequences: KITTI: names or a selection string (``"00,07"``, ``"00-10"``); ``None`` for all.
        workers: local dask workers (default: all cores); ignored with ``scheduler`` or ``client``.
        scheduler: address of an existing dask.distributed scheduler.
        overwrite: replace a store of another config instead of refusing.
        skip_bad_scans: record broken scans, and scans left with fewer than
            ``padding.min_points`` points, as missing instead of failing.
        progress: show a progress bar.
        client: an existing ``distributed.Client`` to use (benchmarks, tests).
        drive_options: :func:`~hapose.datasets.open_drive`'s other arguments (``format``, ``name``,
            ``topic``, ``timestamps``, ``gt``).
        storage_options: the filesystem's options for a store URL (``s3://``: endpoint, region,
            credentials), also sent to the dask workers, which write the shards.

    Raises:
        HaposeError: bad input (dataset, config/store mismatch, a folder that is not a hapose
            store, a store another process is writing, no dask scheduler at ``scheduler``);
            nothing is written then. A scan found
            unusable while preprocessing (``CorruptScanError``) stops the run with its sequence
            incomplete, to be resumed.
    """
    if scheduler and client is None:
        check_scheduler(scheduler)  # before the store is created
    drives = open_drive(drive, sequences=sequences, skip_bad_scans=skip_bad_scans, **(drive_options or {}))
    # The writer holds the store's lock until the end of the run, errors and Ctrl-C included.
    with StoreWriter(store, config, overwrite=overwrite, storage_options=storage_options) as writer:
        return _write(drives, writer, store, config, workers, scheduler, skip_bad_scans, progress, client)


def _write(drives, writer: StoreWriter, store, config: PreprocessConfig, workers, scheduler, skip_bad_scans: bool,
           progress, client) -> PreprocessReport:
    from tqdm.auto import tqdm

    report = PreprocessReport(store=str(store))
    S = config.store.scans_per_shard

    plan: dict[str, list[int]] = {}
    for seq in drives:
        already = writer.sequences.get(seq.name)
        pending = writer.plan_sequence(_meta(seq, config))
        plan[seq.name] = pending
        status = "skipped" if not pending else ("resumed" if already is not None else "written")
        report.sequences[seq.name] = {"num_scans": len(seq), "scans_written": 0, "status": status}
        if status == "skipped":
            logger.info("sequence %s is complete in %s; skipped", seq.name, store)

    todo = [(seq, k) for seq in drives for k in plan[seq.name]]
    if not todo:
        for seq in drives:
            if not writer.sequences[seq.name].get("complete"):
                writer.finish_sequence(seq.name)
        return report

    total = sum(shard_bounds(k, len(seq), S)[1] - shard_bounds(k, len(seq), S)[0] for seq, k in todo)
    t0 = time.perf_counter()
    with contextlib.ExitStack() as stack:
        if client is None:
            client = stack.enter_context(dask_client(workers, scheduler))
        report.workers = len(client.scheduler_info(n_workers=-1)["workers"])
        report.startup_seconds = time.perf_counter() - t0
        t1 = time.perf_counter()
        _run_tasks(
            client,
            writer,
            todo,
            config,
            skip_bad_scans,
            report,
            tqdm(total=total, unit="scan", desc="preprocess", disable=not progress, smoothing=0.1),
        )
        report.seconds = time.perf_counter() - t1
    return report


def _run_tasks(
    client, writer: StoreWriter, todo, config: PreprocessConfig, skip_bad_scans: bool, report: PreprocessReport, bar
) -> None:
    from distributed import as_completed

    S = config.store.scans_per_shard
    location = writer.location
    scan_keys: set[str] = set()
    shard_of: dict[str, tuple[str, list]] = {}
    left: defaultdict[str, int] = defaultdict(int)
    for seq, _ in todo:
        left[seq.name] += 1
    configs = {seq.name: sequence_config(seq, config) for seq, _ in todo}
    kinds = {seq.name: seq for seq, _ in todo}
    # The futures not yet finished, to cancel on an error. A finished one is dropped here: the
    # scheduler recomputes a result lost with its worker for as long as a client holds its future,
    # so holding them all would make a worker lost late in the run redo every shard it had written.
    unfinished: dict[str, object] = {}
    pending = as_completed()
    queue = iter(todo)
    # Scans the driver reads are handed over this many shards ahead of the writes, so a bag of any
    # length never sits in memory whole; KITTI's workers read their own files, all submitted at once.
    ahead = 2 * max(report.workers, 1) + 2
    in_flight = 0

    def submit_shard(seq, k: int) -> None:
        start, stop = shard_bounds(k, len(seq), S)
        cfg = configs[seq.name]
        scans: list = []
        for i in range(start, stop):
            if i in seq.bad_scans:
                scans.append(None)
                continue
            if isinstance(seq, KittiSequence):
                f = client.submit(process_scan, str(seq.scan_paths[i]), int(seq.frame_ids[i]), cfg, pure=False)
            else:
                try:
                    raw = seq.load_scan(i)
                except CorruptScanError as exc:
                    if not skip_bad_scans:
                        raise
                    scans.append(UnusableScan(str(exc).split("; ")[0]))
                    continue
                f = client.submit(process_points, raw, seq.scan_origin(i), int(seq.frame_ids[i]), cfg, pure=False)
            scan_keys.add(f.key)
            scans.append(f)
            unfinished[f.key] = f
            pending.add(f)
        w = client.submit(store_shard, location, seq.name, k, S, len(seq), skip_bad_scans, *scans,
                          storage_options=writer.storage_options, pure=False)
        shard_of[w.key] = (seq.name, scans)
        unfinished[w.key] = w
        pending.add(w)
        bar.update(sum(1 for s in scans if s is None or isinstance(s, UnusableScan)))

    def top_up() -> None:
        nonlocal in_flight
        for seq, k in queue:
            submit_shard(seq, k)
            in_flight += 1
            if not isinstance(seq, KittiSequence) and in_flight >= ahead:
                return

    totals = dict.fromkeys(STEPS, 0.0)
    try:
        top_up()
        for fut in pending:
            unfinished.pop(fut.key, None)
            if fut.status == "error":
                fut.result()  # re-raises the worker's exception here
            if fut.key in scan_keys:
                bar.update(1)
                continue
            name, scans = shard_of.pop(fut.key)
            outcome = fut.result()
            del fut  # not held while the loop waits for the next one (see unfinished)
            if not outcome.written:
                advice = UNUSABLE_ADVICE if isinstance(kinds[name], KittiSequence) else UNUSABLE_ADVICE_OTHER
                raise CorruptScanError(f"{outcome.unusable[min(outcome.unusable)]}; {advice}")
            for step, sec in outcome.seconds.items():
                totals[step] += sec
            writer.record_missing(name, outcome.unusable)
            n = len(scans)
            report.scans_written += n
            report.sequences[name]["scans_written"] += n
            scans.clear()  # release the scans' results on the workers
            in_flight -= 1
            top_up()
            left[name] -= 1
            if left[name] == 0:
                writer.finish_sequence(name)
    except BaseException:
        client.cancel(list(unfinished.values()))
        raise
    finally:
        bar.close()
    report.step_seconds = totals
