"""``hapose predict``: whole-drive batch prediction from a store and a checkpoint.

Windows of W scans slide over each sequence with stride S and run through the network in batches;
their outputs (poses of the window's scans in its first scan's frame) are stitched into one
trajectory per sequence:

* ``chain`` (default): every window is anchored at its first scan, whose pose an earlier window
  gave; with S = W - 1 consecutive windows share exactly that scan.
* ``graph``: all windows' estimates of all scan pairs become edges of one pose graph
  (Open3D ``global_optimization``), so overlapping windows (S < W - 1) are fused rather than
  overwritten.

``benchmarks/predict.py`` measures the drift of both on whole simulated drives (docs/prediction.md
says how to reproduce it and links the current record).

Each scan is read once and sampled by the model's :class:`~hapose.model.sampling.ScanSampler`
with a seed of (seed, scan index), so a scan looks the same in every window that holds it. Scans
missing from the store (skipped as broken) are left out of the windows and their poses
interpolated between their neighbours in time. Trajectories go to ``OUT_DIR/XX.txt`` in KITTI
format (``OUT_DIR/XX.tum`` in TUM format) with ``OUT_DIR/run.json``
(:class:`hapose.trajectories.TrajectoryRun`).

With a :class:`~hapose.registration.refine.RefineConfig` (``--refine icp``) the stitched
trajectory then seeds ICP between nearby stored scans and one pose graph over the sequence
(:func:`trajectory_from_scans`). Without a checkpoint the bundled model predicts
(:func:`hapose.model.checkpoint.read_bundled_checkpoint`).

Imports only :mod:`hapose.model`, :mod:`hapose.store`, :mod:`hapose.registration` and
:mod:`hapose.trajectories` of hapose's stages (and :mod:`hapose.preprocess.config`, to compare
the store's preprocessing with the checkpoint's training store's).
"""

from __future__ import annotations

import hashlib
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from pydantic import Field

from hapose.config import StrictModel
from hapose.errors import ConfigError, DamagedScanError, HaposeError, StoreError, StoreMismatchError
from hapose.registration.refine import RefineConfig

if TYPE_CHECKING:
    from hapose.model import ModelConfig, SampledScans, ScanSampler

logger = logging.getLogger(__name__)


class PredictConfig(StrictModel):
    """How a drive is cut into windows and run, resolved against the checkpoint
    (:meth:`resolve`); ``run.json`` records it.

    Attributes:
        window: W, scans per window, 2 to the training window (None: the training window).
        stride: S between window starts, 1 to W - 1 (None: W - 1, one shared scan).
        batch_size: windows per forward pass.
        device: ``auto``, ``cpu`` or ``cuda`` (:func:`hapose.model.resolve_device`).
        stitch: ``chain`` or ``graph`` (:data:`hapose.trajectories.STITCHERS`).
        seed: the point-sampling seed.
        passes: network passes over each window, whose poses are averaged (test-time
            augmentation): pass k reads point sample k // 2, mirrored left to right when k is
            odd (:meth:`~hapose.model.SampledScans.mirrored`). 1: one pass, the sample of ``seed``.
        refine: geometric refinement of the network's trajectory (``--refine icp``,
            :mod:`hapose.registration.refine`); None: the network alone.
    """

    window: int | None = None
    stride: int | None = None
    batch_size: int = Field(16, ge=1)
    device: str = "auto"
    stitch: str = "chain"
    seed: int = 0
    passes: int = 1
    refine: RefineConfig | None = None

    @property
    def samples(self) -> int:
        """Point samples of each scan the passes read (:func:`samples_for`)."""
        return samples_for(self.passes)

    def resolve(self, model: ModelConfig) -> PredictConfig:
        """The same with window and stride decided for a network of config ``model``.

        Raises:
            ConfigError: a window the checkpoint cannot take, a stride that leaves a gap, an
                unknown stitching, or passes outside 1-64.
        """
        W = model.window if self.window is None else self.window
        if not 2 <= W <= model.window:
            raise ConfigError(
                f"--window {W}: the checkpoint was trained on windows of {model.window}; use 2 to {model.window}"
            )
        S = W - 1 if self.stride is None else self.stride
        if not 1 <= S <= W - 1:
            raise ConfigError(
                f"--stride {S}: consecutive windows must share a scan; use 1 to {W - 1} for windows of {W}"
            )
        if self.stitch not in ("chain", "graph"):
            raise ConfigError(f"--stitch {self.stitch!r}: expected chain or graph")
        if not 1 <= self.passes <= 64:
            raise ConfigError(f"--passes {self.passes}: use 1 to 64 network passes a window")
        return self.model_copy(update={"window": W, "stride": S})


@dataclass
class PredictReport:
    """What a prediction run wrote (``paths``: each sequence's trajectory file) and how fast."""

    out_dir: Path
    sequences: dict[str, dict] = field(default_factory=dict)
    paths: dict[str, Path] = field(default_factory=dict)
    seconds: float = 0.0
    scans: int = 0

    @property
    def scans_per_second(self) -> float:
        return self.scans / self.seconds if self.seconds else 0.0


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return "sha256:" + h.hexdigest()


def samples_for(passes: int) -> int:
    """Point samples of each scan that ``passes`` network passes read: ``ceil(passes / 2)`` (a
    sample, then its mirror)."""
    return -(-passes // 2)


def split_samples(sampler: ScanSampler, stacked: np.ndarray) -> list[SampledScans]:
    """``(F, samples, max(M, R), C)`` rows of :func:`sample_scan` for F scans -> one
    :class:`~hapose.model.SampledScans` a sample."""
    return [sampler.split(np.ascontiguousarray(stacked[:, s])) for s in range(stacked.shape[1])]


def _as_samples(scans: SampledScans | list[SampledScans]) -> list[SampledScans]:
    return list(scans) if isinstance(scans, list | tuple) else [scans]


def sample_seed(seed: int, index: int, sample: int = 0) -> list[int]:
    """The seed of point sample ``sample`` of scan ``index``: ``[seed, index]`` for the first (so a
    scan looks the same in every window that holds it), ``[seed, index, sample]`` for the others."""
    return [int(seed), int(index)] + ([int(sample)] if sample else [])


def sample_scan(sampler: ScanSampler, rows: np.ndarray, seed: int, index: int, samples: int = 1) -> np.ndarray:
    """Scan ``index``'s valid rows -> its ``samples`` point samples, ``(samples, max(M, R), C)``."""
    return np.stack([sampler.sample_rows([rows], np.random.default_rng(sample_seed(seed, index, s)))[0]
                     for s in range(samples)])


class _ScanReader:
    """Map-style dataset: scan ``indices[k]`` of a stored sequence -> its sampled rows
    ``(samples, max(M, R), C)`` (:func:`sample_scan`).

    A scan that cannot be read comes back as its :class:`~hapose.errors.HaposeError`, as data: torch
    re-raises a worker's exception with the worker's traceback folded into its message."""

    def __init__(self, location: str, name: str, indices: np.ndarray, sampler: ScanSampler, seed: int,
                 storage_options: dict | None = None, samples: int = 1):
        self.location, self.name, self.indices, self.sampler, self.seed = location, name, indices, sampler, seed
        self.storage_options, self.samples = storage_options, samples
        self._seq = None

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, k: int) -> np.ndarray | HaposeError:
        from hapose.store import PoseStore

        try:
            if self._seq is None:
                self._seq = PoseStore(self.location, storage_options=self.storage_options).sequence(self.name)
            i = int(self.indices[k])
            return sample_scan(self.sampler, self._seq.scan(i), self.seed, i, self.samples)
        except HaposeError as exc:
            return exc


def read_sampled_scans(
    location: str,
    name: str,
    indices: np.ndarray,
    sampler: ScanSampler,
    *,
    seed: int = 0,
    num_workers: int = 2,
    progress: bool = False,
    on_damaged=None,
    storage_options: dict | None = None,
) -> SampledScans:
    """The model's input for scans ``indices`` of a stored sequence, in order: each sampled by
    ``sampler`` with seed (seed, scan index), so ``points`` is ``(len(indices), M, C)`` (and
    ``reference`` ``(len(indices), R, C)`` for a model that reads one).

    Every scan is checked against its stored checksum. ``on_damaged``: None, a damaged scan raises
    its :class:`~hapose.errors.DamagedScanError`; else ``on_damaged(error)`` is called and the scan
    left out (the result then holds the scans not reported, in order). ``storage_options``: a
    store URL's filesystem options, with which each DataLoader worker opens the store.
    """
    return read_scan_samples(location, name, indices, sampler, seed=seed, num_workers=num_workers,
                             progress=progress, on_damaged=on_damaged, storage_options=storage_options)[0]


def read_scan_samples(
    location: str,
    name: str,
    indices: np.ndarray,
    sampler: ScanSampler,
    *,
    samples: int = 1,
    seed: int = 0,
    num_workers: int = 2,
    progress: bool = False,
    on_damaged=None,
    storage_options: dict | None = None,
) -> list[SampledScans]:
    """:func:`read_sampled_scans` with ``samples`` point samples of every scan (each scan read
    once): one :class:`~hapose.model.SampledScans` a sample, the first the one
    :func:`read_sampled_scans` gives (seeds: :func:`sample_seed`)."""
    from torch.utils.data import DataLoader
    from tqdm.auto import tqdm

    from hapose.pipelines.loading import loader_batches

    loader = DataLoader(
        _ScanReader(location, name, indices, sampler, seed, storage_options, samples), batch_size=64,
        num_workers=num_workers, collate_fn=list,
    )
    rows = []
    with loader_batches(loader) as batches:
        for batch in tqdm(batches, desc=f"read {name}", total=len(loader), unit="batch", disable=not progress,
                          leave=False):
            for item in batch:
                if isinstance(item, DamagedScanError) and on_damaged is not None:
                    on_damaged(item)
                elif isinstance(item, HaposeError):
                    raise item
                else:
                    rows.append(item)
    if not rows:
        raise HaposeError(f"sequence {name} in {location}: none of its {len(indices)} scans could be read")
    return split_samples(sampler, np.stack(rows))


def predict_windows(
    model, scans: SampledScans | list[SampledScans], window: int, stride: int, batch_size: int = 16,
    device: str = "cpu", on_scans=None, passes: int = 1,
) -> tuple[list[int], list[np.ndarray]]:
    """Run the network over windows of a sequence's sampled scans.

    Args:
        model: the network, in eval mode.
        scans: the sequence's sampled scans, in order (:func:`read_sampled_scans`), or several
            point samples of them (:func:`read_scan_samples`), at least ``ceil(passes / 2)``.
        window, stride: W and S (clipped to the sequence).
        on_scans: optional ``callback(n)`` with the number of scans newly covered after a batch.
        passes: network passes over each window, averaged (:attr:`PredictConfig.passes`): pass k
            reads sample k // 2, mirrored when k is odd; their poses' mean, projected onto SE(3).

    Returns:
        ``(starts, window_poses)``: window starts and per window ``(w, 4, 4)`` float64 ``T_first_k``.
    """
    import torch

    from hapose.geometry import nearest_rigid
    from hapose.model import SampledScans
    from hapose.model.sampling import MIRROR
    from hapose.trajectories import window_starts

    samples = _as_samples(scans)
    if len(samples) < samples_for(passes):
        raise ValueError(f"{passes} passes read {samples_for(passes)} point samples of each scan; {len(samples)} given")
    F = len(samples[0].points)
    w = min(window, F)
    starts = window_starts(F, w, min(stride, w - 1))
    window_poses: list[np.ndarray] = []
    covered = 0
    with torch.no_grad():
        for b in range(0, len(starts), batch_size):
            chunk = starts[b : b + batch_size]
            outs = []
            for k in range(passes):
                batch = SampledScans.stack([samples[k // 2].map(lambda a, s=s: a[s : s + w]) for s in chunk])
                if k % 2:
                    batch = batch.mirrored()
                T = model(**batch.inputs(device)).float().cpu().numpy().astype(np.float64)
                outs.append(MIRROR @ T @ MIRROR if k % 2 else T)
            window_poses.extend(outs[0] if passes == 1 else nearest_rigid(np.mean(outs, axis=0)))
            if on_scans is not None:
                on_scans(chunk[-1] + w - covered)
            covered = chunk[-1] + w
    return starts, window_poses


def trajectory_from_scans(
    model, scans: SampledScans, cfg: PredictConfig, *, load_rows=None, name: str = "", progress: bool = False,
) -> tuple[np.ndarray, dict]:
    """One sequence's trajectory from its sampled scans: windows through the network
    (:func:`predict_windows`), stitched (``cfg.stitch``), then refined with ICP when ``cfg.refine``
    is set. ``hapose predict`` and :class:`hapose.PoseEstimator` both go through here.

    Args:
        model: the network, in eval mode.
        scans: the valid scans' model input, in order; a list of ``cfg.samples`` point samples
            of them for ``cfg.passes`` > 2 (:func:`read_scan_samples`).
        cfg: the resolved config (:meth:`PredictConfig.resolve`).
        load_rows: ``load_rows(k)`` -> valid scan k's rows ``(N, 6)`` x y z nx ny nz (LiDAR frame),
            needed by the refinement.
        name: the sequence, for the progress bars (``predict XX``, ``refine XX``).

    Returns:
        ``(poses_velo, info)``: ``(K, 4, 4)`` ``T_velo0_veloi`` of the K valid scans, and the
        figures ``run.json`` records (``windows``, ``inference_seconds``, ``seconds_per_window``,
        and ``refine`` with ``refine_seconds_per_window`` when refined).
    """
    from tqdm.auto import tqdm

    from hapose.trajectories import STITCHERS

    first = _as_samples(scans)[0]
    bar = tqdm(total=len(first.points), desc=f"predict {name}".strip(), unit="scan", disable=not progress)
    t1 = time.perf_counter()
    starts, window_poses = predict_windows(
        model, scans, cfg.window, cfg.stride, cfg.batch_size, cfg.device, on_scans=bar.update, passes=cfg.passes
    )
    t_infer = time.perf_counter() - t1
    bar.close()
    info = {"windows": len(starts), "inference_seconds": t_infer, "seconds_per_window": t_infer / len(starts)}
    poses_velo = STITCHERS[cfg.stitch](len(first.points), starts, window_poses)
    if cfg.refine is not None:
        from hapose.registration.refine import refine_trajectory

        K = len(first.points)
        bar = tqdm(total=max(K - 1, 0), desc=f"refine {name}".strip(), unit="pair", disable=not progress)
        try:
            refined = refine_trajectory(load_rows, K, poses_velo, cfg.refine, on_pairs=bar.update)
        finally:
            bar.close()
        poses_velo = refined.poses_velo
        info["refine"] = refined.summary()
        info["refine_seconds_per_window"] = refined.seconds / len(starts)
        info["seconds_per_window"] = (t_infer + refined.seconds) / len(starts)
    return poses_velo, info


def check_preprocess_config(ckpt: dict, ckpt_name: str, store, *, allow_mismatch: bool = False) -> dict:
    """Compare the preprocessing config of a checkpoint's training store with ``store``'s, in the
    fields a model depends on (:func:`hapose.preprocess.config.model_input_differences`) and the
    channels. ``ckpt_name`` names the checkpoint in messages.

    Returns:
        What ``run.json`` records of the check: ``preprocess_check`` (``same``, ``mismatch
        allowed`` with ``preprocess_mismatch``, or ``not made`` for a checkpoint that records
        no preprocessing config, which is logged as a warning).

    Raises:
        StoreMismatchError: the fields differ and ``allow_mismatch`` is false.
    """
    from hapose.preprocess.config import model_input_differences, preset_for

    if "preprocess_config" not in ckpt:
        logger.warning(
            "%s records no preprocessing config (an older checkpoint): %s could not be checked against the "
            "preprocessing of its training store",
            ckpt_name,
            store.location,
        )
        return {"preprocess_check": "not made: the checkpoint records no preprocessing config"}
    differing = model_input_differences(ckpt["preprocess_config"], store.attrs["preprocess_config"])
    channels = list(ckpt.get("channels", [])), store.channels
    if channels[0] != channels[1]:
        differing["channels"] = channels
    if not differing:
        return {"preprocess_check": "same"}
    fields = "; ".join(f"{k} is {a!r} in training, {b!r} here" for k, (a, b) in differing.items())
    preset = preset_for(ckpt["preprocess_config"])
    how = (
        f"with 'hapose preprocess --config {preset}' (the training store's config)"
        if preset
        else "with the training store's config in a --config file (no preset has it; 'hapose inspect --json' prints it)"
    )
    what = f"{ckpt_name} was trained on a store preprocessed otherwise than {store.location} ({fields})"
    if not allow_mismatch:
        raise StoreMismatchError(
            f"{what}; preprocess the drives into a new store {how}, or pass --allow-config-mismatch to predict anyway"
        )
    logger.warning("%s; predicting anyway (--allow-config-mismatch)", what)
    return {
        "preprocess_check": "mismatch allowed",
        "preprocess_mismatch": {k: {"checkpoint": a, "store": b} for k, (a, b) in differing.items()},
    }


def stored_rows(seq, channels: list[str], indices: np.ndarray):
    """What the refinement reads of a stored sequence: ``load_rows(k)`` -> the rows ``(N, 6)``
    x y z nx ny nz (LiDAR frame) of scan ``indices[k]`` followed by its removed ground's where the
    sequence keeps it (:attr:`~hapose.store.StoredSequence.has_ground`), each checked against its
    digest.

    Args:
        seq: the :class:`~hapose.store.StoredSequence`.
        channels: the store's channels (:attr:`~hapose.store.PoseStore.channels`).
        indices: ``(F,)`` the scans that take part, in order.

    Raises:
        StoreError: the store keeps no normals.
    """
    channels = list(channels)
    missing = [c for c in ("x", "y", "z", "nx", "ny", "nz") if c not in channels]
    if missing:
        raise StoreError(
            f"sequence {seq.name} in {seq.location} stores no {', '.join(missing)}; --refine icp needs the normals "
            "that 'hapose preprocess' stores"
        )
    cols = [channels.index(c) for c in ("x", "y", "z", "nx", "ny", "nz")]
    if not seq.has_ground:
        return lambda k: seq.scan(int(indices[k]))[:, cols]
    return lambda k: np.vstack([seq.scan(int(indices[k]))[:, cols], seq.ground(int(indices[k]))[:, cols]])


def warn_no_ground(seq) -> None:
    """Log that a sequence's refinement goes without the ground, and why."""
    why = (f"store schema {seq.schema_version}, an older hapose's" if seq.schema_version < 3
           else "preprocessed with ground.keep_points 0")
    logger.warning(
        "sequence %s in %s keeps no ground points (%s): --refine icp registers its scans without their ground, "
        "which leaves height, roll and pitch less constrained; preprocess it again with the default preset to "
        "keep them", seq.name, seq.location, why,
    )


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
    storage_options: dict | None = None,
) -> PredictReport:
    """Predict whole-sequence trajectories; see the module docstring.

    Args:
        store_location: a store written by ``hapose preprocess``.
        checkpoint: a checkpoint written by ``hapose train``; None: the bundled model
            (:func:`hapose.model.checkpoint.read_bundled_checkpoint`, docs/model_card.md).
        out_dir: where ``XX.txt`` (or ``XX.tum``) and ``run.json`` go.
        sequences: names (a list: parse a selection such as ``"00,07"`` with
            :func:`hapose.datasets.parse_sequences`); default every complete sequence.
        config: windows, batches, device, stitching and seed (:class:`PredictConfig`).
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

    from hapose.model import ScanSampler, load_model, read_checkpoint, resolve_device
    from hapose.model.checkpoint import BUNDLED_NAME, model_config, read_bundled_checkpoint
    from hapose.store import PoseStore
    from hapose.trajectories import TrajectoryRun
    from hapose.trajectories.files import check_format

    if isinstance(sequences, str):
        raise TypeError("sequences is a list of names; parse a selection with hapose.datasets.parse_sequences")
    check_format(pose_format)
    config = config or PredictConfig()
    store = PoseStore(store_location, storage_options=storage_options)
    device = resolve_device(config.device)
    if checkpoint is None:
        ckpt, ckpt_sha256 = read_bundled_checkpoint()
        ckpt_label = f"the bundled model {BUNDLED_NAME}"
    else:
        ckpt = read_checkpoint(checkpoint)
        ckpt_sha256 = file_sha256(Path(checkpoint))
        ckpt_label = str(checkpoint)
    mcfg = model_config(ckpt)
    cfg = config.model_copy(update={"device": device}).resolve(mcfg)
    names = sequences or store.complete_sequences
    if not names:
        incomplete = ", ".join(store.sequence_names)
        raise StoreError(
            f"{store_location} holds no complete sequence (incomplete: {incomplete}); re-run 'hapose preprocess' "
            "with the same arguments to finish them"
            if incomplete
            else f"{store_location} holds no sequence; run 'hapose preprocess' first"
        )
    for name in names:
        store.sequence(name)  # raises naming what the store holds
    checked = check_preprocess_config(ckpt, ckpt_label, store, allow_mismatch=allow_config_mismatch)
    model = load_model(ckpt, cfg.device)
    sampler = ScanSampler(mcfg)

    run = TrajectoryRun(out_dir, "hapose", pose_format)
    t_all = time.perf_counter()
    for name in names:
        seq = store.sequence(name)
        t0 = time.perf_counter()
        valid = seq.array("scan_ok").astype(bool)
        indices = np.flatnonzero(valid)
        if len(indices) < 2:
            raise HaposeError(
                f"sequence {name} in {store_location} has {len(indices)} valid scans; prediction needs at least 2"
            )
        damaged: list[int] = []

        def skip(exc: DamagedScanError, damaged=damaged) -> None:
            logger.warning("%s; left out and interpolated (--skip-bad-scans)", exc)
            damaged.append(exc.index)

        scans = read_scan_samples(
            str(store_location), name, indices, sampler, samples=cfg.samples, seed=cfg.seed,
            num_workers=num_workers, progress=progress, on_damaged=skip if skip_bad_scans else None,
            storage_options=storage_options,
        )
        if damaged:
            valid[damaged] = False
            indices = np.flatnonzero(valid)
            if len(indices) < 2:
                raise HaposeError(
                    f"sequence {name} in {store_location} has {len(indices)} valid scans once {len(damaged)} damaged "
                    "ones are left out; prediction needs at least 2"
                )
        t_read = time.perf_counter() - t0
        load_rows = stored_rows(seq, store.channels, indices) if cfg.refine is not None else None
        if cfg.refine is not None and not seq.has_ground:
            warn_no_ground(seq)
        poses_velo, figures = trajectory_from_scans(model, scans, cfg, load_rows=load_rows, name=name,
                                                    progress=progress)
        if cfg.refine is not None:
            figures["refine"]["ground"] = seq.has_ground
        info = {
            "num_scans": int(len(valid)),
            "windows": figures.pop("windows"),
            "missing_frames": [int(f) for f in seq.array("frame_ids")[~seq.array("scan_ok").astype(bool)]],
            "damaged_frames": [int(f) for f in seq.array("frame_ids")[sorted(damaged)]],
            "read_seconds": t_read,
            **figures,
        }
        run.write_sequence(name, poses_velo, valid, seq.array("timestamps"), seq.T_cam0_velo, info)
        # the whole sequence, its trajectory file written
        info["seconds"] = time.perf_counter() - t0
        info["scans_per_second"] = len(valid) / info["seconds"]
    seconds = time.perf_counter() - t_all
    run.finish(
        parameters={**cfg.model_dump(mode="json"), "sampling": sampler.parameters()},
        sources={
            "checkpoint": f"bundled:{BUNDLED_NAME}" if checkpoint is None else str(checkpoint),
            "checkpoint_sha256": ckpt_sha256,
            "checkpoint_step": int(ckpt["step"]),
            "store": str(store_location),
            "store_fingerprint": store.fingerprint,
            "trained_on_store": ckpt["store_fingerprint"],
            **checked,
        },
        seconds=seconds,
    )
    return PredictReport(out_dir=Path(out_dir), sequences=run.sequences, paths=run.paths, seconds=seconds,
                         scans=run.scans)
