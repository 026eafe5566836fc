"""``hapose train``: windows from a store, a trainer loop with hooks, validation.

- :mod:`~hapose.pipelines.train.config`: the run's config (``model`` and ``train`` sections).
- :mod:`~hapose.pipelines.train.data`: windows of a store as a torch Dataset.
- :mod:`~hapose.pipelines.train.augment`: rigid augmentations of a window.
- :mod:`~hapose.pipelines.train.trainer`: the step and the loop, :class:`Hook`.
- :mod:`~hapose.pipelines.train.hooks`: moving average, metrics, progress, validation, checkpoints.
- :mod:`~hapose.pipelines.train.schedule`, :mod:`~hapose.pipelines.train.optim`: learning rate,
  moving average and optimiser.
- :mod:`~hapose.pipelines.train.validation`: window APE against input-blind guesses.
- :mod:`~hapose.pipelines.train.run`: :func:`run_train`, which puts them together.
"""

from hapose.pipelines.train.config import AugmentConfig, RunConfig, TrainConfig, load_run_config
from hapose.pipelines.train.data import WindowDataset, WindowSpec, collate, valid_starts
from hapose.pipelines.train.run import TrainReport, run_train
from hapose.pipelines.train.trainer import Hook, StepResult, Trainer
from hapose.pipelines.train.validation import ValidationResult, validate_windows

__all__ = [
    "AugmentConfig",
    "Hook",
    "RunConfig",
    "StepResult",
    "TrainConfig",
    "TrainReport",
    "Trainer",
    "ValidationResult",
    "WindowDataset",
    "WindowSpec",
    "collate",
    "load_run_config",
    "run_train",
    "valid_starts",
    "validate_windows",
]
