"""The network over the windows of a sequence, with test-time passes."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np

from hapose.pipelines.predict.config import samples_for

if TYPE_CHECKING:
    from hapose.model import HAPoseNet, SampledScans


def predict_windows(
    model: HAPoseNet, scans: SampledScans | Sequence[SampledScans], window: int, stride: int, batch_size: int = 16,
    device: str = "cpu", on_scans: Callable[[int], object] | None = None, passes: int = 1,
) -> tuple[list[int], list[np.ndarray]]:
    """Run the network over windows of a sequence's sampled scans.

    Args:
        model: the network, in eval mode.
        scans: the sequence's sampled scans, in order, or several point samples of them
            (:attr:`~hapose.pipelines.predict.inputs.SequenceInput.samples`), at least
            ``ceil(passes / 2)``.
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

    samples = [scans] if isinstance(scans, SampledScans) else list(scans)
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
