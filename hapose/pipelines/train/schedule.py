"""The learning-rate schedule and the weights' moving average, as functions of the step (and
the average's in-place update)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

from hapose.pipelines.train.config import TrainConfig

if TYPE_CHECKING:
    import torch


def lr_factor(step: int, cfg: TrainConfig) -> float:
    """Linear warm-up to 1, then cosine decay to ``min_lr_ratio`` at ``steps``."""
    if cfg.warmup_steps and step < cfg.warmup_steps:
        return (step + 1) / cfg.warmup_steps
    span = max(1, cfg.steps - cfg.warmup_steps)
    progress = min(1.0, (step - cfg.warmup_steps) / span)
    return cfg.min_lr_ratio + (1 - cfg.min_lr_ratio) * 0.5 * (1 + math.cos(math.pi * progress))


def ema_decay_at(updates: int, decay: float) -> float:
    """The decay of the weight average after ``updates`` earlier updates: ``(1 + n) / (3 + n)``
    up to ``decay``.

    The average then spans about the last half of the steps so far, until that reaches the
    horizon ``1 / (1 - decay)``: a short run averages its own later steps, not its initial
    weights (a fixed 0.998 from step 1 still holds 13 % of the first step's weights at step
    1,000), and a long one averages as long as asked.
    """
    return min(decay, (1.0 + updates) / (3.0 + updates))


def ema_update(avg: Sequence[torch.Tensor], new: Sequence[torch.Tensor], updates: torch.Tensor | int,
               decay: float) -> None:
    """One update of the average, in place: ``d * avg + (1 - d) * new`` with
    ``d = ema_decay_at(updates)``, for all parameters at once (one read of the counter per step,
    not one per parameter, which on CUDA would be a device sync each)."""
    d = ema_decay_at(int(updates), decay)
    for a, n in zip(avg, new):
        a.lerp_(n, 1.0 - d)
