"""The inference engine: a checkpoint's network, its sampler and a resolved
:class:`~hapose.pipelines.predict.config.PredictConfig`, one sequence's trajectory at a time.

``hapose predict``, :class:`hapose.PoseEstimator`, the benchmarks and the experiments all predict
through :class:`InferenceEngine`: windows through the network, stitched (``chain`` or ``graph``),
then refined with ICP and one pose graph over the sequence when the config says so.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from hapose.pipelines.predict.config import PredictConfig
from hapose.pipelines.predict.inputs import SequenceInput, read_sequence, sample_rows
from hapose.pipelines.predict.windows import predict_windows

if TYPE_CHECKING:
    from hapose.errors import DamagedScanError
    from hapose.model import Checkpoint, SampledScans
    from hapose.registration.refine import Init, RefineConfig, RefineResult
    from hapose.store import StoredSequence


class SequenceTrajectory(NamedTuple):
    """One sequence's trajectory (:meth:`InferenceEngine.trajectory`).

    Attributes:
        poses_velo: ``(K, 4, 4)`` ``T_velo0_veloi`` of the K valid scans.
        figures: what ``run.json`` records (``windows``, ``inference_seconds``,
            ``seconds_per_window``, and ``refine`` with ``refine_seconds_per_window`` when refined).
        refined: the refinement's result (its per-scan quality, :meth:`RefineResult.quality`);
            None for the network alone.
    """

    poses_velo: np.ndarray
    figures: dict[str, Any]
    refined: RefineResult | None


class InferenceEngine:
    """Predicts trajectories with one checkpoint's network.

    Args:
        checkpoint: the :class:`~hapose.model.Checkpoint` (its network is loaded here).
        config: windows, batches, device, stitching, passes and refinement; resolved against the
            checkpoint's network (:meth:`PredictConfig.resolve`), its device resolved too.

    Raises:
        ConfigError: a window, stride or passes the network cannot take; an unavailable device.
    """

    def __init__(self, checkpoint: Checkpoint, config: PredictConfig | None = None):
        from hapose.model import ScanSampler, resolve_device

        config = config or PredictConfig()
        model_config = checkpoint.model_config
        self.checkpoint = checkpoint
        self.config = config.model_copy(update={"device": resolve_device(config.device)}).resolve(model_config)
        self.model = checkpoint.load_model(self.config.device)
        self.sampler = ScanSampler(model_config)

    @property
    def window(self) -> int:
        """W, scans per window."""
        return int(self.config.window or 0)

    def read(self, seq: StoredSequence, indices: np.ndarray, *, registration_channels: Sequence[str] | None = None,
             num_workers: int = 2, progress: bool = False,
             on_damaged: Callable[[DamagedScanError], None] | None = None,
             storage_options: dict[str, Any] | None = None) -> SequenceInput:
        """Scans ``indices`` of a stored sequence, read once: the network's point samples (as many
        as the passes read) and, with ``registration_channels`` (the store's channels), the rows
        the refinement registers (:func:`~hapose.pipelines.predict.inputs.read_sequence`;
        ``storage_options``: a store URL's, with which its workers open it)."""
        return read_sequence(seq, indices, self.sampler, samples=self.config.samples, seed=self.config.seed,
                             registration_channels=registration_channels, num_workers=num_workers,
                             progress=progress, on_damaged=on_damaged, storage_options=storage_options)

    def sample(self, rows: Sequence[np.ndarray], indices: Sequence[int] | np.ndarray) -> list[SampledScans]:
        """In-memory scans' valid rows -> the network's point samples, as :meth:`read` samples
        stored scans with the same indices."""
        return sample_rows(self.sampler, rows, indices, seed=self.config.seed, samples=self.config.samples)

    def windows(self, samples: Sequence[SampledScans],
                on_scans: Callable[[int], object] | None = None) -> tuple[list[int], list[np.ndarray]]:
        """Window starts and each window's ``(w, 4, 4)`` poses ``T_first_k``
        (:func:`~hapose.pipelines.predict.windows.predict_windows`)."""
        c = self.config
        return predict_windows(self.model, list(samples), self.window, int(c.stride or 0), c.batch_size, c.device,
                               on_scans=on_scans, passes=c.passes)

    def stitch(self, num_scans: int, starts: list[int], window_poses: list[np.ndarray]) -> np.ndarray:
        """The windows as one ``(K, 4, 4)`` ``T_velo0_veloi`` trajectory (``config.stitch``)."""
        from hapose.trajectories import STITCHERS

        return STITCHERS[self.config.stitch](num_scans, starts, window_poses)

    def refine(self, registration_rows: Sequence[np.ndarray], init_poses: np.ndarray | None, *,
               init: Init = "poses", config: RefineConfig | None = None,
               on_pairs: Callable[[int], None] | None = None) -> RefineResult:
        """ICP and one pose graph over the scans' registration rows
        (:func:`~hapose.registration.refine.refine_trajectory`), from ``init_poses`` (``init``:
        ``poses``) or from constant velocity; ``config`` default ``config.refine`` or the
        refinement's defaults."""
        from hapose.registration.refine import refine_trajectory

        rows = list(registration_rows)
        return refine_trajectory(lambda k: rows[k], len(rows), init_poses, config or self.config.refine,
                                 init=init, poses_name="network", on_pairs=on_pairs)

    def trajectory(self, samples: Sequence[SampledScans], registration_rows: Sequence[np.ndarray] | None = None, *,
                   name: str = "", progress: bool = False) -> SequenceTrajectory:
        """One sequence's trajectory: windows through the network, stitched, then refined when
        ``config.refine`` is set.

        Args:
            samples: the valid scans' point samples (:attr:`SequenceInput.samples`).
            registration_rows: the same scans' rows for the refinement, needed when it is on.
            name: the sequence, for the progress bars (``predict XX``, ``refine XX``).

        Returns:
            The :class:`SequenceTrajectory`.
        """
        from tqdm.auto import tqdm

        samples = list(samples)
        K = len(samples[0].points)
        bar = tqdm(total=K, desc=f"predict {name}".strip(), unit="scan", disable=not progress)
        t1 = time.perf_counter()
        starts, window_poses = self.windows(samples, on_scans=bar.update)
        t_infer = time.perf_counter() - t1
        bar.close()
        info: dict[str, Any] = {"windows": len(starts), "inference_seconds": t_infer,
                                "seconds_per_window": t_infer / len(starts)}
        poses_velo = self.stitch(K, starts, window_poses)
        refined = None
        if self.config.refine is not None:
            if registration_rows is None:
                raise ValueError("the refinement needs the scans' registration rows")
            bar = tqdm(total=max(K - 1, 0), desc=f"refine {name}".strip(), unit="pair", disable=not progress)
            try:
                refined = self.refine(registration_rows, poses_velo, on_pairs=bar.update)
            finally:
                bar.close()
            poses_velo = refined.poses_velo
            info["refine"] = refined.summary()
            info["refine_seconds_per_window"] = refined.seconds / len(starts)
            info["seconds_per_window"] = (t_infer + refined.seconds) / len(starts)
        return SequenceTrajectory(poses_velo, info, refined)

    def network_trajectory(self, samples: Sequence[SampledScans]) -> np.ndarray:
        """The network's stitched trajectory alone, ``(K, 4, 4)`` ``T_velo0_veloi``, whatever
        ``config.refine`` says."""
        samples = list(samples)
        starts, window_poses = self.windows(samples)
        return self.stitch(len(samples[0].points), starts, window_poses)
