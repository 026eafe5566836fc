"""The hooks of a training run: moving average, metrics, progress, validation, checkpoints,
TensorBoard.

Each does one thing after the steps it is due at; :func:`hapose.pipelines.train.run.run_train`
puts them in order (moving average first, so validation and checkpoints see this step's).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from hapose.config import flatten
from hapose.errors import MissingDependencyError
from hapose.pipelines.train.trainer import Hook, StepResult, Trainer

if TYPE_CHECKING:
    from torch.utils.tensorboard import SummaryWriter

    from hapose.pipelines.train.validation import ValidationResult


def last_result(trainer: Trainer) -> StepResult:
    """The result of the step the trainer just took (a hook's ``after_step`` comes after one).

    Raises:
        AttributeError: no step yet, as reading a figure of its missing result would.
    """
    if trainer.last is None:
        raise AttributeError("the trainer has taken no step yet; after_step runs after one")
    return trainer.last


def due(step: int, every: int, last: int) -> bool:
    """Whether an event every ``every`` steps is due after ``step`` (always at the last step)."""
    return step % every == 0 or step == last


class MetricsLog:
    """``metrics.jsonl``: one JSON object a line, appended and flushed as it comes; a context
    manager that closes the file. ``listeners`` receive each event once it is written (the
    TensorBoard hook mirrors them)."""

    def __init__(self, path: Path):
        self.path = path
        self._file = path.open("a")
        self.listeners: list[Callable[[dict], None]] = []

    def write(self, event: dict) -> None:
        self._file.write(json.dumps(event) + "\n")
        self._file.flush()
        for listener in self.listeners:
            listener(event)

    def __enter__(self) -> MetricsLog:
        return self

    def __exit__(self, *exc) -> None:
        self._file.close()


class EMAHook(Hook):
    """The weights' exponential moving average (:func:`~hapose.pipelines.train.schedule.ema_update`),
    updated after every step; ``module`` is the averaged network, which validation and
    prediction use, and checkpoints keep it under ``ema``."""

    def __init__(self, model, decay: float):
        from torch.optim.swa_utils import AveragedModel

        from hapose.pipelines.train.schedule import ema_update

        self.average = AveragedModel(model, multi_avg_fn=lambda avg, new, n: ema_update(avg, new, n, decay))
        self.module = self.average.module

    def after_step(self) -> None:
        self.average.update_parameters(self.trainer.model)

    def state_dict(self) -> dict:
        return {"ema": self.average.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.average.load_state_dict(state["ema"])


class MetricsHook(Hook):
    """Every ``every`` steps, a ``train`` event: loss and its parts, gradient norm, learning rate,
    windows per second since the last event and time since the start."""

    def __init__(self, log: MetricsLog, every: int, last_step: int):
        self.log, self.every, self.last_step = log, every, last_step
        self.rate = 0.0

    def before_train(self) -> None:
        self.t_start = self.t_log = time.perf_counter()
        self.windows = 0

    def after_step(self) -> None:
        t, r = self.trainer.step, last_result(self.trainer)
        self.windows += r.windows
        if not due(t, self.every, self.last_step):
            return
        now = time.perf_counter()
        self.rate = self.windows / max(now - self.t_log, 1e-9)
        self.log.write({"event": "train", "step": t, "loss": r.loss, "loss_translation": r.translation,
                        "loss_rotation": r.rotation, "grad_norm": r.grad_norm, "lr": r.lr,
                        "windows_per_s": self.rate, "elapsed_s": now - self.t_start})
        self.t_log, self.windows = now, 0


class ProgressHook(Hook):
    """A progress bar of the steps, with the loss and the rate of the last metrics event."""

    def __init__(self, total: int, metrics: MetricsHook, enabled: bool = True):
        self.total, self.metrics, self.enabled = total, metrics, enabled

    def before_train(self) -> None:
        from tqdm.auto import tqdm

        self.bar = tqdm(
            total=self.total, initial=self.trainer.step, unit="step", desc="train", disable=not self.enabled
        )

    def after_step(self) -> None:
        if due(self.trainer.step, self.metrics.every, self.metrics.last_step):
            self.bar.set_postfix(loss=f"{last_result(self.trainer).loss:.4f}", win_s=f"{self.metrics.rate:.1f}")
        self.bar.update(1)

    def after_train(self) -> None:
        self.bar.close()


class ValidationHook(Hook):
    """Every ``every`` steps, the window APE on the validation windows
    (:func:`~hapose.pipelines.train.validation.validate_windows`) of ``model`` (the moving
    average when the run keeps one), as a ``val`` event; ``last`` keeps the latest result."""

    def __init__(
        self,
        dataset,
        guesses: dict,
        model,
        log: MetricsLog,
        *,
        every: int,
        last_step: int,
        batch_size: int,
        device: str,
    ):
        self.dataset, self.guesses, self.model, self.log = dataset, guesses, model, log
        self.every, self.last_step, self.batch_size, self.device = every, last_step, batch_size, device
        self.last: ValidationResult | None = None

    def after_step(self) -> None:
        from hapose.pipelines.train.validation import validate_windows

        step = self.trainer.step
        if not due(step, self.every, self.last_step):
            return
        self.last = validate_windows(
            self.model, self.dataset, self.device, batch_size=self.batch_size, guesses=self.guesses
        )
        self.log.write({"event": "val", "step": step, **self.last.to_dict()})
        self.trainer.model.train()


class CheckpointHook(Hook):
    """Every ``every`` steps, ``step_XXXXXXX.pt`` and ``last.pt`` (written atomically): the run's
    own record (``record``: version, config, store), the trainer's state and every hook's.

    In a distributed run every rank has one, since the ranks' RNG states are gathered when a
    checkpoint is due; ``write`` (rank 0 alone) writes the files.
    """

    def __init__(self, directory: Path, record: dict, *, every: int, last_step: int, write: bool = True):
        self.directory, self.record, self.every, self.last_step = directory, record, every, last_step
        self.write = write

    def after_step(self) -> None:
        from hapose.model.checkpoint import write_checkpoint

        step = self.trainer.step
        if not due(step, self.every, self.last_step):
            return
        rng_states = self.trainer.rng_states()
        if not self.write:
            return
        state = {**self.record, **self.trainer.state_dict(rng_states), "ema": None}
        for hook in self.trainer.hooks:
            state.update(hook.state_dict())
        write_checkpoint(self.directory / f"step_{step:07d}.pt", state)
        write_checkpoint(self.directory / "last.pt", state)


TENSORBOARD_INSTALL = "pip install 'hapose[tensorboard]'"


def require_tensorboard() -> None:
    """Raise :class:`MissingDependencyError` when the optional ``tensorboard`` package is missing
    (before a run starts, not at its first event)."""
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        raise MissingDependencyError(
            f"--tensorboard needs the tensorboard package, which is not installed: {TENSORBOARD_INSTALL}"
        ) from None


class TensorBoardHook(Hook):
    """Every event of ``metrics.jsonl`` also as TensorBoard scalars in ``directory``, which stays
    the record (this is a view of it): ``train/loss``, ``train/lr``, ... at each ``train``
    event's step, ``val/ape_t``, ``val/turning/ape_t``, ... at each validation's.

    A resumed run appends a new events file and hides the events the interrupted run wrote after
    the checkpoint it resumes from (TensorBoard's ``purge_step``), which ``metrics.jsonl`` keeps.
    """

    def __init__(self, log: MetricsLog, directory: Path):
        require_tensorboard()
        self.log, self.directory = log, Path(directory)
        self.writer: SummaryWriter | None = None

    def before_train(self) -> None:
        from torch.utils.tensorboard import SummaryWriter

        step = self.trainer.step
        self.writer = SummaryWriter(str(self.directory), purge_step=step + 1 if step else None)
        self.log.listeners.append(self.write)

    def write(self, event: dict) -> None:
        if self.writer is None:  # before_train makes the writer, then listens
            raise AttributeError("TensorBoardHook.write before before_train: no SummaryWriter yet")
        kind, step = event["event"], event["step"]
        for key, value in flatten(event).items():
            if key in ("event", "step") or isinstance(value, bool) or not isinstance(value, int | float):
                continue
            self.writer.add_scalar(f"{kind}/{key.replace('.', '/')}", value, step)

    def after_train(self) -> None:
        if self.writer is not None:
            self.log.listeners.remove(self.write)
            self.writer.close()
