"""The Python API in three lines::

    from hapose import PoseEstimator

    est = PoseEstimator.from_pretrained()          # the bundled model, or a checkpoint path
    poses = est.estimate(scans)                    # (K, 4, 4) T_scan0_scani

``scans`` is a list of ``(N, 3)`` x y z or ``(N, 4)`` x y z reflectance arrays in the LiDAR frame
(metres), in driving order. Each is preprocessed with the model's own preprocessing config (the one
of its training store, as ``hapose preprocess`` would with that preset), then windows and stitching
run as in ``hapose predict``: the poses equal ``hapose predict``'s on a drive of the same scans.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hapose.errors import CheckpointError, InvalidDatasetError

if TYPE_CHECKING:
    from hapose.model import Checkpoint

logger = logging.getLogger(__name__)


class PoseEstimator:
    """A trained network with the preprocessing and prediction settings it runs with.

    Make one with :meth:`from_pretrained`; :meth:`estimate` gives the poses of a list of scans.

    Attributes:
        preprocess_config: the :class:`~hapose.preprocess.PreprocessConfig` scans go through.
        predict_config: the resolved :class:`~hapose.pipelines.predict.PredictConfig` (window,
            stride, stitching, refinement).
        source: what the model was read from (``bundled:hapose-cpu-v1.pt`` or a path).
    """

    def __init__(self, checkpoint: Checkpoint, *, device: str = "auto", refine: bool = False, loops: bool = True,
                 window: int | None = None, stride: int | None = None, batch_size: int = 16, stitch: str = "chain",
                 passes: int = 1):
        from hapose.pipelines.predict import InferenceEngine, predict_config
        from hapose.preprocess.config import PreprocessConfig

        if checkpoint.preprocess_config is None:
            raise CheckpointError(
                f"{checkpoint.source} records no preprocessing config (an older checkpoint); the API preprocesses "
                "scans with the model's own config: use 'hapose preprocess' and 'hapose predict' with it instead"
            )
        self.source = checkpoint.source
        self.preprocess_config = PreprocessConfig.model_validate(checkpoint.preprocess_config)
        options = dict(window=window, stride=stride, batch_size=batch_size, device=device, stitch=stitch,
                       passes=passes)
        self._engine = InferenceEngine(checkpoint, predict_config(
            options, refine="icp" if refine else "none", loops=("on" if loops else "off") if refine else None))
        self.predict_config = self._engine.config

    @classmethod
    def from_pretrained(cls, checkpoint: str | Path | None = None, **options: Any) -> PoseEstimator:
        """The bundled model (docs/model_card.md), or a checkpoint written by ``hapose train``.

        Args:
            checkpoint: a checkpoint path; None for the bundled model.
            **options: ``device`` (``auto``, ``cpu``, ``cuda``), ``refine`` (True: ICP and a pose
                graph from the network's poses, as ``--refine icp``), ``loops`` (with ``refine``:
                close the scans' loops, default True, as ``--loops``), ``window``, ``stride``,
                ``batch_size``, ``stitch``, ``passes`` (as ``hapose predict``'s options).

        Raises:
            CheckpointNotFoundError, CheckpointError: no such checkpoint, or not one of hapose's.
            ConfigError: an option the model cannot take.
        """
        from hapose.model import load_checkpoint

        return cls(load_checkpoint(checkpoint), **options)

    def estimate(self, scans: Sequence[np.ndarray], timestamps: Sequence[float] | None = None, *,
                 kitti_correction: bool = False, progress: bool = False) -> np.ndarray:
        """The poses of ``scans`` in the first scan's frame.

        Args:
            scans: K >= 2 arrays ``(N, 3)`` x y z or ``(N, 4)`` x y z reflectance, metres, LiDAR frame.
            timestamps: ``(K,)`` seconds, used to interpolate the pose of a scan left with too few
                points; default 10 Hz.
            kitti_correction: apply KITTI's vertical-angle fix when the model's preprocessing has it
                (for scans of KITTI's own HDL-64 data, as ``hapose preprocess`` does for the KITTI
                layout); off for any other sensor.
            progress: show progress bars.

        Returns:
            ``(K, 4, 4)`` float64 ``T_scan0_scani``, the first the identity (a scan left with too few
            points gets a pose interpolated in time between its neighbours').

        Raises:
            InvalidDatasetError: fewer than 2 scans, a scan of another shape, timestamps of another
                length or not increasing, or fewer than 2 scans usable after preprocessing.
        """
        from tqdm.auto import tqdm

        from hapose.preprocess import load_preprocess_config
        from hapose.preprocess.scan import preprocess_scan, too_few_points
        from hapose.trajectories import interpolate_missing

        K = len(scans)
        if K < 2:
            raise InvalidDatasetError(f"estimate() got {K} scan(s); a trajectory needs at least 2")
        times = _timestamps(timestamps, K)
        cfg = self.preprocess_config.for_drive(kitti_correction)
        refine = self.predict_config.refine is not None
        if refine and not cfg.ground.keep_points:
            # the ground the default preset keeps for the refinement (a model's config may predate it)
            keep = load_preprocess_config("fast").ground.keep_points
            cfg = cfg.model_copy(update={"ground": cfg.ground.model_copy(update={"keep_points": keep})})
        rows, ground, valid = [], [], np.zeros(K, dtype=bool)
        for i in tqdm(range(K), desc="preprocess", unit="scan", disable=not progress):
            result = preprocess_scan(_as_scan(scans[i], i), i, cfg)
            problem = too_few_points(result, cfg)
            if problem is not None:
                logger.warning("scan %d %s; its pose is interpolated", i, problem)
                continue
            rows.append(result.points[: result.num_points])
            if refine and result.ground_points is not None:
                ground.append(result.ground_points[: result.ground_num_points])
            valid[i] = True
        indices = np.flatnonzero(valid)
        if len(indices) < 2:
            raise InvalidDatasetError(f"only {len(indices)} of the {K} scans keep enough points after preprocessing; "
                                      "a trajectory needs at least 2")
        # what the refinement registers: the scan's points and its ground, as a store keeps them
        registration = [np.vstack([r[:, :6], g[:, :6]]) for r, g in zip(rows, ground)] if ground else \
            [r[:, :6] for r in rows]
        samples = self._engine.sample(rows, indices)
        poses_velo = self._engine.trajectory(samples, registration, progress=progress).poses_velo
        T = np.full((K, 4, 4), np.nan)
        T[valid] = poses_velo
        return interpolate_missing(T, valid, times)


def _as_scan(scan, i: int) -> np.ndarray:
    a = np.asarray(scan)
    real = np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)
    if a.ndim != 2 or a.shape[1] not in (3, 4) or not real:
        raise InvalidDatasetError(
            f"scan {i} has shape {a.shape} ({a.dtype}); expected (N, 3) x y z or (N, 4) x y z reflectance numbers"
        )
    out = np.zeros((len(a), 4), dtype=np.float32)
    out[:, : a.shape[1]] = a
    return out


def _timestamps(timestamps, K: int) -> np.ndarray:
    if timestamps is None:
        return np.arange(K) / 10.0
    t = np.asarray(timestamps, dtype=np.float64)
    if t.shape != (K,):
        raise InvalidDatasetError(f"timestamps has shape {t.shape}; expected ({K},), one per scan")
    if not np.isfinite(t).all() or np.any(np.diff(t) <= 0):
        raise InvalidDatasetError("timestamps must be finite and increase strictly")
    return t
