"""``hapose evaluate``: read GT and estimated KITTI pose files, evaluate, write JSON and plots.

Every input is read and checked (files present, equal lengths, valid rows, rigid matrices) before
anything is computed or written, so a bad folder costs nothing and leaves nothing behind.
"""

from __future__ import annotations

import json
import logging
import re
from pathlib import Path

import numpy as np

from hapose.datasets.kitti import parse_sequences
from hapose.errors import DatasetNotFoundError, InvalidDatasetError
from hapose.eval.evaluation import EvaluationReport, check_protocol, evaluate_sequence
from hapose.eval.report import report_json
from hapose.trajectories.kitti_format import read_kitti_poses, write_text_atomic

log = logging.getLogger(__name__)

_POSE_FILE = re.compile(r"(\d{2})\.txt")
_GT_RULE = "GT_DIR must be a folder of KITTI pose files XX.txt or a KITTI root holding poses/XX.txt"
_EST_RULE = "EST_DIR must be a folder of KITTI pose files XX.txt, as `hapose predict` writes"


def _pose_files(folder: Path) -> dict[str, Path]:
    return {m.group(1): p for p in sorted(folder.iterdir()) if p.is_file() and (m := _POSE_FILE.fullmatch(p.name))}


def resolve_gt_dir(gt_dir: str | Path) -> Path:
    """The folder holding the GT's ``XX.txt``: ``GT_DIR/poses`` if it exists (a KITTI root), else ``GT_DIR``.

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
    gt_dir: str | Path, est_dir: str | Path, sequences: str | list[str] | None = None
) -> list[tuple[str, Path, Path]]:
    """Pair GT and estimate files by sequence name.

    Args:
        gt_dir: a folder of ``XX.txt`` or a KITTI root holding ``poses/XX.txt``.
        est_dir: a folder of ``XX.txt``.
        sequences: a selection such as ``"00,07"`` or ``"00-10"`` (or a list of names);
            ``None`` takes every sequence present on both sides.

    Returns:
        ``(name, gt_path, est_path)`` per sequence, in the selection's order (else sorted).

    Raises:
        DatasetNotFoundError: a folder is missing, holds no pose file, the two share no
            sequence, or an asked sequence is missing on one side (the message lists what exists).
        InvalidDatasetError: a malformed selection.
    """
    gt = resolve_gt_dir(gt_dir)
    est_dir = Path(est_dir)
    if not est_dir.is_dir():
        raise DatasetNotFoundError(f"{est_dir} does not exist or is not a folder; {_EST_RULE}")
    gt_files = _pose_files(gt)
    est_files = _pose_files(est_dir)
    if not gt_files:
        raise DatasetNotFoundError(f"{gt} holds no KITTI pose file XX.txt; {_GT_RULE}")
    if not est_files:
        raise DatasetNotFoundError(f"{est_dir} holds no KITTI pose file XX.txt; {_EST_RULE}")
    names = parse_sequences(sequences) if isinstance(sequences, str) or sequences is None else list(sequences)
    if names is None:
        names = sorted(set(gt_files) & set(est_files))
        if not names:
            raise DatasetNotFoundError(
                f"{gt} (sequences {_names(gt_files)}) and {est_dir} (sequences {_names(est_files)}) share no "
                "sequence; name each estimate file after its GT sequence, XX.txt"
            )
    for name in names:
        for folder, files in ((gt, gt_files), (est_dir, est_files)):
            if name not in files:
                raise DatasetNotFoundError(
                    f"{folder / (name + '.txt')} does not exist; {folder} holds sequences {_names(files)}; "
                    "ask for those with --sequences"
                )
    return [(n, gt_files[n], est_files[n]) for n in names]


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
) -> EvaluationReport:
    """Evaluate estimated KITTI-format trajectories against their GT.

    Poses are compared as written (KITTI: ``T_world_cam0_i`` in the camera-0 frame), as evo's
    ``kitti`` mode and the KITTI devkit do.

    Args:
        gt_dir: a folder of GT ``XX.txt``, or a KITTI root holding ``poses/XX.txt``.
        est_dir: a folder of estimated ``XX.txt``, and optionally the ``run.json`` of
            ``hapose predict`` or ``hapose baseline``: its ``seconds_per_window`` goes into the
            table, its ``method`` and ``parameters`` into the report (for ``hapose report``).
        sequences: selection such as ``"00,07"``; default every sequence present on both sides.
        protocol: ``"windows"`` (the seed paper's), ``"sequence"`` or ``"all"``.
        window: scans per window (window protocol).
        num_windows: windows per sequence, spread evenly (fewer on short sequences).
        json_path: write the report there as JSON (atomically).
        plots_dir: write ``XX_top.png`` and ``XX_errors.png`` there.

    Returns:
        The report, one :class:`~hapose.eval.evaluation.SequenceEvaluation` per sequence.

    Raises:
        ConfigError: bad protocol options.
        DatasetNotFoundError: missing folders, files or sequences.
        InvalidDatasetError: a malformed line or non-rigid matrix (file:line), or an estimate
            whose length differs from its GT's.
    """
    check_protocol(protocol, window, num_windows)
    if plots_dir is not None:
        from hapose.eval.plots import pyplot

        pyplot()  # a missing matplotlib fails here, before any work
    pairs = select_sequences(gt_dir, est_dir, sequences)
    loaded: list[tuple[str, Path, Path, np.ndarray, np.ndarray]] = []
    for name, gt_path, est_path in pairs:
        gt = read_kitti_poses(gt_path)
        est = read_kitti_poses(est_path)
        if len(gt) != len(est):
            raise InvalidDatasetError(
                f"{est_path} has {len(est)} poses but {gt_path} has {len(gt)}; an estimate needs one pose "
                "per GT scan (line i for scan i)"
            )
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
        from hapose.eval.plots import plot_sequence

        for res in report.sequences:
            report.plot_paths += [str(p) for p in plot_sequence(res, plots_dir)]
    if json_path is not None:
        report.json_path = str(json_path)
        write_text_atomic(json_path, report_json(report))
    return report
