"""``hapose evaluate``: read GT and estimated trajectory files (KITTI or TUM, found by name:
:mod:`hapose.trajectories.files`), evaluate, write JSON and plots.

Every input is read and checked (files present, equal lengths, valid rows, rigid matrices, TUM
timestamps that agree) before anything is computed or written, so a bad folder costs nothing and
leaves nothing behind.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

from hapose.datasets.kitti import parse_sequences
from hapose.errors import DatasetNotFoundError, InvalidDatasetError
from hapose.eval.evaluation import EvaluationReport, check_protocol, evaluate_sequence
from hapose.eval.report import report_json
from hapose.trajectories.files import (
    NAMES_TEXT,
    accepted_names,
    check_format,
    read_trajectory,
    trajectory_files,
)
from hapose.trajectories.kitti_format import write_text_atomic
from hapose.trajectories.tum_format import tum_line_number

log = logging.getLogger(__name__)

_GT_RULE = f"GT_DIR must be a folder of trajectory files ({NAMES_TEXT}) or a KITTI root holding poses/XX.txt"
_EST_RULE = f"EST_DIR must be a folder of trajectory files ({NAMES_TEXT}), as `hapose predict` writes"
#: How far the timestamps of paired TUM poses may differ (s).
TIMESTAMP_ATOL = 1e-3


def resolve_gt_dir(gt_dir: str | Path) -> Path:
    """The folder holding the GT's trajectory files: ``GT_DIR/poses`` if it exists (a KITTI root),
    else ``GT_DIR``.

    Raises:
        DatasetNotFoundError: ``GT_DIR`` does not exist or is not a folder.
    """
    gt_dir = Path(gt_dir)
    if (gt_dir / "poses").is_dir():
        return gt_dir / "poses"
    if not gt_dir.is_dir():
        raise DatasetNotFoundError(f"{gt_dir} does not exist or is not a folder; {_GT_RULE}")
    return gt_dir


def _names(d: dict[str, Path]) -> str:
    return ", ".join(d) if d else "no sequence"


def select_sequences(
    gt_dir: str | Path, est_dir: str | Path, sequences: str | list[str] | None = None, pose_format: str = "auto"
) -> list[tuple[str, Path, Path]]:
    """Pair GT and estimate files by sequence name.

    Args:
        gt_dir: a folder of trajectory files (``XX.txt``, ``XX.tum``, ...:
            :mod:`hapose.trajectories.files`) or a KITTI root holding ``poses/XX.txt``.
        est_dir: a folder of trajectory files.
        sequences: a selection such as ``"00,07"`` or ``"00-10"`` (or a list of names);
            ``None`` takes every sequence present on both sides.
        pose_format: the format to read where a folder holds a sequence in both (``auto``:
            KITTI; ``kitti`` or ``tum``).

    Returns:
        ``(name, gt_path, est_path)`` per sequence, in the selection's order (else sorted).

    Raises:
        DatasetNotFoundError: a folder is missing, holds no pose file, the two share no
            sequence, or an asked sequence is missing on one side (the message lists what exists).
        InvalidDatasetError: a malformed selection.
        ConfigError: an unknown format.
    """
    check_format(pose_format, auto=True)
    gt = resolve_gt_dir(gt_dir)
    est_dir = Path(est_dir)
    if not est_dir.is_dir():
        raise DatasetNotFoundError(f"{est_dir} does not exist or is not a folder; {_EST_RULE}")
    gt_files = trajectory_files(gt, pose_format)
    est_files = trajectory_files(est_dir, pose_format)
    if not gt_files:
        raise DatasetNotFoundError(f"{gt} holds no trajectory file; {_GT_RULE}")
    if not est_files:
        raise DatasetNotFoundError(f"{est_dir} holds no trajectory file; {_EST_RULE}")
    names = parse_sequences(sequences) if isinstance(sequences, str) or sequences is None else list(sequences)
    if names is None:
        names = sorted(set(gt_files) & set(est_files))
        if not names:
            raise DatasetNotFoundError(
                f"{gt} (sequences {_names(gt_files)}) and {est_dir} (sequences {_names(est_files)}) share no "
                "sequence; name each estimate file after its GT sequence, XX.txt or XX.tum"
            )
    for name in names:
        for folder, files in ((gt, gt_files), (est_dir, est_files)):
            if name not in files:
                raise DatasetNotFoundError(
                    f"{folder} holds no trajectory of sequence {name} ({accepted_names(name)}); it holds sequences "
                    f"{_names(files)}; ask for those with --sequences"
                )
    return [(n, gt_files[n], est_files[n]) for n in names]


def check_timestamps(gt_path: Path, gt_times: np.ndarray, est_path: Path, est_times: np.ndarray) -> None:
    """Paired poses (by index) of two TUM files must carry the same time, to :data:`TIMESTAMP_ATOL`.

    Raises:
        InvalidDatasetError: naming the first pair that differs, by file and line.
    """
    off = np.flatnonzero(np.abs(est_times - gt_times) > TIMESTAMP_ATOL)
    if off.size:
        i = int(off[0])
        raise InvalidDatasetError(
            f"{est_path}:{tum_line_number(est_path, i)} is at {est_times[i]:.6f} s but "
            f"{gt_path}:{tum_line_number(gt_path, i)} at {gt_times[i]:.6f} s; poses are paired line by line, "
            f"so their timestamps must agree to {TIMESTAMP_ATOL * 1e3:g} ms"
        )


def read_run_info(est_dir: Path) -> tuple[str | None, dict, dict[str, float]]:
    """What ``EST_DIR/run.json`` (written by ``hapose predict`` or ``hapose baseline``) says about
    the method: ``(method, parameters, seconds_per_window per sequence)``.

    The file is optional, so anything missing or unreadable is only logged: an older ``run.json``
    without ``method`` gives ``None``.
    """
    path = est_dir / "run.json"
    if not path.is_file():
        return None, {}, {}
    try:
        run = json.loads(path.read_text())
        seqs = run.get("sequences", {})
        timing = {k: float(v["seconds_per_window"]) for k, v in seqs.items() if "seconds_per_window" in v}
    except (ValueError, TypeError, AttributeError, KeyError) as exc:
        log.warning("ignoring %s: no readable sequences.XX.seconds_per_window (%s)", path, exc)
        return None, {}, {}
    method = run.get("method")
    params = run.get("parameters")
    return (str(method) if method is not None else None), (params if isinstance(params, dict) else {}), timing


def run_evaluate(
    gt_dir: str | Path,
    est_dir: str | Path,
    sequences: str | list[str] | None = None,
    protocol: str = "windows",
    window: int = 10,
    num_windows: int = 100,
    json_path: str | Path | None = None,
    plots_dir: str | Path | None = None,
    pose_format: str = "auto",
) -> EvaluationReport:
    """Evaluate estimated trajectories (KITTI or TUM files) against their GT.

    Poses are compared as written (hapose's files: ``T_world_cam0_i`` in the camera-0 frame), as
    evo's ``kitti`` mode and the KITTI devkit do, paired by index (line i for scan i). Where both
    files of a pair are TUM, their timestamps must agree to :data:`TIMESTAMP_ATOL`.

    Args:
        gt_dir: a folder of GT trajectory files (``XX.txt``, ``XX.tum``, ...:
            :mod:`hapose.trajectories.files`), or a KITTI root holding ``poses/XX.txt``.
        est_dir: a folder of estimated trajectory files, and optionally the ``run.json`` of
            ``hapose predict`` or ``hapose baseline``: its ``seconds_per_window`` goes into the
            table, its ``method`` and ``parameters`` into the report (for ``hapose report``).
        sequences: selection such as ``"00,07"``; default every sequence present on both sides.
        protocol: ``"windows"`` (the seed paper's), ``"sequence"`` or ``"all"``.
        window: scans per window (window protocol).
        num_windows: windows per sequence, spread evenly (fewer on short sequences).
        json_path: write the report there as JSON (atomically).
        plots_dir: write ``XX_top.png`` and ``XX_errors.png`` there, and ``XX_quality.png``
            where ``est_dir`` holds the sequence's ``XX.quality.csv`` (a refined run's).
        pose_format: the format to read where a folder holds a sequence in both (``auto``:
            KITTI; ``kitti`` or ``tum``).

    Returns:
        The report, one :class:`~hapose.eval.evaluation.SequenceEvaluation` per sequence.

    Raises:
        ConfigError: bad protocol options or format.
        DatasetNotFoundError: missing folders, files or sequences.
        InvalidDatasetError: a malformed line or non-rigid matrix (file:line), an estimate
            whose length differs from its GT's, or TUM timestamps that differ (file:line).
    """
    check_protocol(protocol, window, num_windows)
    check_format(pose_format, auto=True)
    if plots_dir is not None:
        from hapose.eval.plots import pyplot

        pyplot()  # a missing matplotlib fails here, before any work
    pairs = select_sequences(gt_dir, est_dir, sequences, pose_format)
    loaded: list[tuple[str, Path, Path, np.ndarray, np.ndarray]] = []
    for name, gt_path, est_path in pairs:
        gt, gt_times = read_trajectory(gt_path)
        est, est_times = read_trajectory(est_path)
        if len(gt) != len(est):
            raise InvalidDatasetError(
                f"{est_path} has {len(est)} poses but {gt_path} has {len(gt)}; an estimate needs one pose "
                "per GT scan (line i for scan i)"
            )
        if gt_times is not None and est_times is not None:
            check_timestamps(gt_path, gt_times, est_path, est_times)
        loaded.append((name, gt_path, est_path, gt, est))

    method, parameters, timing = read_run_info(Path(est_dir))
    report = EvaluationReport(
        gt_dir=str(resolve_gt_dir(gt_dir)), est_dir=str(est_dir), protocol=protocol, window=window,
        num_windows=num_windows, method=method, method_parameters=parameters,
    )
    for name, gt_path, est_path, gt, est in loaded:
        res = evaluate_sequence(name, gt, est, protocol=protocol, window=window, num_windows=num_windows)
        res.gt_path, res.est_path = str(gt_path), str(est_path)
        res.seconds_per_window = timing.get(name)
        log.info("sequence %s: %d scans evaluated", name, res.num_scans)
        report.sequences.append(res)

    if plots_dir is not None:
        from hapose.eval.plots import QUALITY_COLUMNS, plot_quality, plot_sequence
        from hapose.trajectories import quality_file_name, read_quality
        from hapose.trajectories.files import run_record

        record = run_record(Path(est_dir)) or {}
        for res in report.sequences:
            report.plot_paths += [str(p) for p in plot_sequence(res, plots_dir)]
            quality_path = Path(est_dir) / quality_file_name(res.name)
            # a refined run's per-scan quality, plotted along the drive; a file left by an earlier
            # refined run into the folder of one that was not is not this trajectory's
            sequences = record.get("sequences")
            seq_record = sequences.get(res.name) if isinstance(sequences, dict) else None
            refined = isinstance(seq_record, dict) and bool(seq_record.get("refine"))
            if quality_path.is_file() and refined:
                quality = read_quality(quality_path, QUALITY_COLUMNS)
                ape = res.per_scan["ape_t_m"] if len(quality["frame"]) == res.num_scans else None
                report.plot_paths.append(str(plot_quality(res.name, quality, plots_dir, ape_t_m=ape)))
    if json_path is not None:
        report.json_path = str(json_path)
        write_text_atomic(json_path, report_json(report))
    return report
