"""``hapose predict``'s run: a store and a checkpoint in, one trajectory file a sequence out.

:func:`run_predict` reads as its steps: open the store and the checkpoint, choose the sequences,
check that the store was preprocessed as the checkpoint's training store was, load the engine,
predict each sequence (read its scans once, windows, stitch, refine) and write it, then record
the run (``run.json``).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hapose.errors import DamagedScanError, HaposeError, StoreError, StoreMismatchError
from hapose.pipelines.predict.config import PredictConfig
from hapose.registration.quality import ranges, sequence_quality, weak_scans
from hapose.trajectories.quality_file import quality_file_name

if TYPE_CHECKING:
    from hapose.model import Checkpoint
    from hapose.pipelines.predict.sequence import InferenceEngine
    from hapose.store import PoseStore, StoredSequence
    from hapose.trajectories import TrajectoryRun

# the name log lines have carried since prediction was one module
logger = logging.getLogger("hapose.pipelines.predict")


@dataclass
class PredictReport:
    """What a prediction run wrote (``paths``: each sequence's trajectory file) and how fast."""

    out_dir: Path
    sequences: dict[str, dict[str, Any]] = field(default_factory=dict)
    paths: dict[str, Path] = field(default_factory=dict)
    seconds: float = 0.0
    scans: int = 0

    @property
    def scans_per_second(self) -> float:
        return self.scans / self.seconds if self.seconds else 0.0


def run_predict(
    store_location: str | Path,
    checkpoint: str | Path | None,
    out_dir: str | Path,
    *,
    sequences: list[str] | None = None,
    config: PredictConfig | None = None,
    num_workers: int = 2,
    progress: bool = True,
    allow_config_mismatch: bool = False,
    skip_bad_scans: bool = False,
    pose_format: str = "kitti",
    storage_options: dict[str, Any] | None = None,
) -> PredictReport:
    """Predict whole-sequence trajectories (docs/prediction.md).

    Args:
        store_location: a store written by ``hapose preprocess``.
        checkpoint: a checkpoint written by ``hapose train``; None: the bundled model
            (:func:`hapose.model.checkpoint.read_bundled_checkpoint`, docs/model_card.md).
        out_dir: where ``XX.txt`` (or ``XX.tum``) and ``run.json`` go.
        sequences: names (a list: parse a selection such as ``"00,07"`` with
            :func:`hapose.datasets.parse_sequences`); default every complete sequence.
        config: windows, batches, device, stitching, seed, passes and refinement (:class:`PredictConfig`).
        num_workers: DataLoader workers reading scans.
        allow_config_mismatch: predict on a store preprocessed otherwise than the checkpoint's
            training store (a warning, and ``run.json`` records it) instead of refusing.
        skip_bad_scans: a damaged scan (missing chunk, checksum mismatch) is left out and
            interpolated like a scan missing from the store, and listed in run.json
            (``sequences.XX.damaged_frames``), instead of failing.
        pose_format: ``kitti`` (``XX.txt``) or ``tum`` (``XX.tum``, with the store's timestamps);
            the same poses either way.
        storage_options: the filesystem's options for a store URL (endpoint, credentials).

    Raises:
        HaposeError: a bad store, checkpoint or option (an unknown format among them), a store
            without a complete sequence, or a sequence of fewer than 2 valid scans.
        StoreMismatchError: the store's preprocessing differs from the training store's in what
            the model depends on (:func:`check_preprocess_config`).
        DamagedScanError: a damaged scan, without ``skip_bad_scans``.
        OutputError: ``out_dir`` is a file or cannot be created.
    """
    from hapose.model import load_checkpoint, resolve_device
    from hapose.pipelines.predict.sequence import InferenceEngine
    from hapose.store import PoseStore
    from hapose.trajectories import TrajectoryRun
    from hapose.trajectories.files import check_format

    if isinstance(sequences, str):
        raise TypeError("sequences is a list of names; parse a selection with hapose.datasets.parse_sequences")
    check_format(pose_format)
    config = config or PredictConfig()
    store = PoseStore(store_location, storage_options=storage_options)
    config = config.model_copy(update={"device": resolve_device(config.device)})
    ckpt = load_checkpoint(checkpoint)
    config = config.resolve(ckpt.model_config)
    names = select_sequences(store, sequences)
    checked = check_preprocess_config(ckpt, store, allow_mismatch=allow_config_mismatch)
    engine = InferenceEngine(ckpt, config)

    run = TrajectoryRun(out_dir, "hapose", pose_format)
    t_all = time.perf_counter()
    for name in names:
        predict_sequence(engine, store, store.sequence(name), run, num_workers=num_workers, progress=progress,
                         skip_bad_scans=skip_bad_scans)
    seconds = time.perf_counter() - t_all
    run.finish(parameters=run_parameters(engine), sources=run_sources(ckpt, store, checked), seconds=seconds)
    return PredictReport(out_dir=Path(out_dir), sequences=run.sequences, paths=run.paths, seconds=seconds,
                         scans=run.scans)


def select_sequences(store: PoseStore, sequences: list[str] | None) -> list[str]:
    """The sequences to predict: those named (each checked to be in the store), or every complete one.

    Raises:
        StoreError: the store holds no complete sequence, or not one of those named.
    """
    names = sequences or store.complete_sequences
    if not names:
        incomplete = ", ".join(store.sequence_names)
        raise StoreError(
            f"{store.location} holds no complete sequence (incomplete: {incomplete}); re-run 'hapose preprocess' "
            "with the same arguments to finish them"
            if incomplete
            else f"{store.location} holds no sequence; run 'hapose preprocess' first"
        )
    for name in names:
        store.sequence(name)  # raises naming what the store holds
    return list(names)


def predict_sequence(engine: InferenceEngine, store: PoseStore, seq: StoredSequence, run: TrajectoryRun, *,
                     num_workers: int = 2, progress: bool = True, skip_bad_scans: bool = False) -> None:
    """One sequence: its valid scans read once, their trajectory (:meth:`InferenceEngine.trajectory`),
    written to the run folder with its figures.

    Raises:
        HaposeError: fewer than 2 valid scans (before or after leaving damaged ones out).
        DamagedScanError: a damaged scan, without ``skip_bad_scans``.
    """
    t0 = time.perf_counter()
    refine = engine.config.refine is not None
    stored = seq.array("scan_ok").astype(bool)  # the scans the store holds
    valid = stored.copy()  # and of them, those read (damaged ones left out below)
    indices = np.flatnonzero(valid)
    if len(indices) < 2:
        raise HaposeError(
            f"sequence {seq.name} in {store.location} has {len(indices)} valid scans; prediction needs at least 2"
        )

    def skip(exc: DamagedScanError) -> None:
        logger.warning("%s; left out and interpolated (--skip-bad-scans)", exc)

    inputs = engine.read(seq, indices, registration_channels=store.channels if refine else None,
                         num_workers=num_workers, progress=progress, on_damaged=skip if skip_bad_scans else None,
                         storage_options=store.storage_options)
    if inputs.damaged:
        valid[inputs.damaged] = False
        if int(valid.sum()) < 2:
            raise HaposeError(
                f"sequence {seq.name} in {store.location} has {int(valid.sum())} valid scans once "
                f"{len(inputs.damaged)} damaged ones are left out; prediction needs at least 2"
            )
    t_read = time.perf_counter() - t0
    if refine and not seq.has_ground:
        warn_no_ground(seq)
    poses_velo, figures, refined = engine.trajectory(inputs.samples, inputs.registration_rows, name=seq.name,
                                                     progress=progress)
    frame_ids = seq.array("frame_ids")
    if refined is not None:
        figures["refine"]["ground"] = seq.has_ground
        quality = sequence_quality(refined.quality(), valid, frame_ids)
        weak = weak_scans(quality)
        # run.json names scans by frame, as XX.quality.csv does (the refinement numbers the valid scans 0..)
        frames = frame_ids[valid]
        figures["refine"]["weak_scans"] = weak
        figures["refine"]["pairs_dropped"] = [[int(frames[i]), int(frames[j])]
                                              for i, j in figures["refine"]["pairs_dropped"]]
        if figures["refine"]["loop_closure"] is not None:
            for lp in figures["refine"]["loop_closure"]["loops"]:
                lp["scans"] = [int(frames[k]) for k in lp["scans"]]
        if weak:
            logger.info("sequence %s: %d scans weakly registered: %s (%s)", seq.name, len(weak), ranges(weak),
                        quality_file_name(seq.name))
    info = {
        "num_scans": int(len(valid)),
        "windows": figures.pop("windows"),
        "missing_frames": [int(f) for f in frame_ids[~stored]],
        "damaged_frames": [int(f) for f in frame_ids[sorted(inputs.damaged)]],
        "read_seconds": t_read,
        **figures,
    }
    run.write_sequence(seq.name, poses_velo, valid, seq.array("timestamps"), seq.T_cam0_velo, info)
    if refined is not None:
        run.write_quality(seq.name, quality)
    # the whole sequence, its trajectory file written
    info["seconds"] = time.perf_counter() - t0
    info["scans_per_second"] = len(valid) / info["seconds"]


def run_parameters(engine: InferenceEngine) -> dict[str, Any]:
    """What ``run.json`` records as the run's parameters: the resolved config and the sampling."""
    return {**engine.config.model_dump(mode="json"), "sampling": engine.sampler.parameters()}


def run_sources(ckpt: Checkpoint, store: PoseStore, checked: dict[str, Any]) -> dict[str, Any]:
    """What ``run.json`` records as the run's sources: the checkpoint, the store and their check."""
    return {
        "checkpoint": ckpt.source,
        "checkpoint_sha256": ckpt.sha256,
        "checkpoint_step": ckpt.step,
        "store": str(store.location),
        "store_fingerprint": store.fingerprint,
        "trained_on_store": ckpt.store_fingerprint,
        **checked,
    }


def check_preprocess_config(ckpt: Checkpoint, store: PoseStore, *, allow_mismatch: bool = False) -> dict[str, Any]:
    """Compare the preprocessing config of a checkpoint's training store with ``store``'s, in the
    fields a model depends on (:func:`hapose.preprocess.config.model_input_differences`) and the
    channels.

    Returns:
        What ``run.json`` records of the check: ``preprocess_check`` (``same``, ``mismatch
        allowed`` with ``preprocess_mismatch``, or ``not made`` for a checkpoint that records
        no preprocessing config, which is logged as a warning).

    Raises:
        StoreMismatchError: the fields differ and ``allow_mismatch`` is false.
    """
    from hapose.preprocess.config import model_input_differences, preset_for

    trained = ckpt.preprocess_config
    if trained is None:
        logger.warning(
            "%s records no preprocessing config (an older checkpoint): %s could not be checked against the "
            "preprocessing of its training store",
            ckpt.label,
            store.location,
        )
        return {"preprocess_check": "not made: the checkpoint records no preprocessing config"}
    differing = model_input_differences(trained, store.attrs["preprocess_config"])
    channels = ckpt.channels, store.channels
    if channels[0] != channels[1]:
        differing["channels"] = channels
    if not differing:
        return {"preprocess_check": "same"}
    fields = "; ".join(f"{k} is {a!r} in training, {b!r} here" for k, (a, b) in differing.items())
    preset = preset_for(trained)
    how = (
        f"with 'hapose preprocess --config {preset}' (the training store's config)"
        if preset
        else "with the training store's config in a --config file (no preset has it; 'hapose inspect --json' prints it)"
    )
    what = f"{ckpt.label} was trained on a store preprocessed otherwise than {store.location} ({fields})"
    if not allow_mismatch:
        raise StoreMismatchError(
            f"{what}; preprocess the drives into a new store {how}, or pass --allow-config-mismatch to predict anyway"
        )
    logger.warning("%s; predicting anyway (--allow-config-mismatch)", what)
    return {
        "preprocess_check": "mismatch allowed",
        "preprocess_mismatch": {k: {"checkpoint": a, "store": b} for k, (a, b) in differing.items()},
    }


def warn_no_ground(seq: StoredSequence) -> None:
    """Log that a sequence's refinement goes without the ground, and why."""
    why = (f"store schema {seq.schema_version}, an older hapose's" if seq.schema_version < 3
           else "preprocessed with ground.keep_points 0")
    logger.warning(
        "sequence %s in %s keeps no ground points (%s): --refine icp registers its scans without their ground, "
        "which leaves height, roll and pitch less constrained; preprocess it again with the default preset to "
        "keep them", seq.name, seq.location, why,
    )
