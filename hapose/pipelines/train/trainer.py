"""The training loop: one optimisation step at a time, and hooks for everything else.

:class:`Trainer` owns the step (forward, pair loss, backward, clipping, optimiser and scheduler,
mixed precision on CUDA). What a run does around the steps (moving average, metrics, progress,
validation, checkpoints) is a :class:`Hook`, called in order after every step; a hook reads the
trainer's state and never changes how a step is computed.

Under torchrun each rank runs a trainer on its share of the batch (:mod:`.distributed`): the
network is wrapped in DDP, which averages the gradients, and the loss a step reports is the mean
over the ranks, as one process would compute it over the whole batch.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from hapose.errors import HaposeError
from hapose.model.loss import LossConfig
from hapose.pipelines.train.distributed import PeerStoppedError, Ranks, all_gather, all_mean, another_rank_failed


@dataclass(frozen=True)
class StepResult:
    """What one step measured.

    Attributes:
        loss: the total loss; translation (m^2) and rotation (rad): its parts.
        grad_norm: the gradients' norm before clipping.
        lr: the learning rate after the step (the next step's).
        windows: windows in the batch.
    """

    loss: float
    translation: float
    rotation: float
    grad_norm: float
    lr: float
    windows: int


class Hook:
    """Something a run does around its steps; :meth:`Trainer.train` sets ``self.trainer``."""

    trainer: Trainer

    def before_train(self) -> None:
        """Once, before the first step (of this process: after a resume, at the resumed step)."""

    def state_dict(self) -> dict:
        """What the hook keeps in a checkpoint (``{}``: nothing)."""
        return {}

    def load_state_dict(self, state: dict) -> None:
        """Continue from a checkpoint's record (the whole checkpoint dict)."""

    def after_step(self) -> None:
        """After each step; ``self.trainer.step`` is the number of steps done, ``.last`` its result."""

    def after_train(self) -> None:
        """Once at the end, also when a step or a hook raised."""


def _nonfinite_inputs(batch: dict, inputs: dict, gt) -> str:
    """What of a batch is not finite, as ``"the points are not finite (NaN or inf) in the window of
    sequence 07 from scan 12"`` (up to 3 windows named), or ``""`` when all of it is finite."""
    import torch

    for what, tensors in (("the points", list(inputs.values())), ("the GT poses", [gt])):
        bad = torch.zeros(gt.shape[0], dtype=torch.bool, device=gt.device)
        for t in tensors:
            bad |= ~torch.isfinite(t).flatten(1).all(1)
        rows = bad.nonzero().flatten().tolist()
        if rows:
            names = [f"sequence {batch['sequence'][b]} from scan {batch['start'][b]}" for b in rows[:3]]
            more = f" and {len(rows) - 3} more" if len(rows) > 3 else ""
            windows = "window" if len(rows) == 1 else "windows"
            return f"{what} are not finite (NaN or inf) in the {windows} of {', '.join(names)}{more}"
    return ""


class Trainer:
    """Steps of the pose network over batches of windows.

    Args:
        model: the network (in training mode while it steps).
        optimizer, scheduler: torch's; the scheduler steps once per step.
        loader: batches of :func:`hapose.pipelines.train.data.collate`, as many as steps remain.
        loss: the pair loss's config.
        device: ``cpu`` or ``cuda``.
        amp: mixed precision (CUDA only; bfloat16 where supported, else float16 with a scaler).
        grad_clip: the gradients' norm is clipped to this.
        hooks: called in this order after every step.
        source: the store the batches are read from, as errors name it.
        ranks: this process's rank (:class:`~hapose.pipelines.train.distributed.Ranks`); when
            distributed, ``loader`` gives this rank's share of each batch and the steps go
            through DDP. ``model`` stays the plain network (hooks and checkpoints use it).
    """

    def __init__(self, model, optimizer, scheduler, loader, *, loss: LossConfig, device: str, amp: bool,
                 grad_clip: float, hooks: Sequence[Hook] = (), source: str = "the store", ranks: Ranks | None = None):
        import torch

        self.model, self.optimizer, self.scheduler, self.loader = model, optimizer, scheduler, loader
        self.ranks = ranks or Ranks()
        self.network = model
        if self.ranks.distributed:
            from torch.nn.parallel import DistributedDataParallel

            # every parameter gets a gradient at every step (no unused-parameter search)
            self.network = DistributedDataParallel(
                model, device_ids=[self.ranks.local_rank] if device == "cuda" else None
            )
        self.loss_cfg, self.device, self.grad_clip, self.source = loss, device, grad_clip, source
        self.step = 0
        self.last: StepResult | None = None
        self.hooks = list(hooks)
        self.use_amp = amp and device == "cuda"
        self.amp_dtype = torch.bfloat16 if self.use_amp and torch.cuda.is_bf16_supported() else torch.float16
        self.scaler = torch.amp.GradScaler("cuda", enabled=self.use_amp and self.amp_dtype == torch.float16)

    def train(self) -> None:
        """Run the remaining steps with the hooks around them."""
        try:
            for hook in self.hooks:
                hook.trainer = self
                hook.before_train()
            self.model.train()
            for batch in self.loader:
                self.last = self.run_step(batch)
                self.step += 1
                for hook in self.hooks:
                    hook.after_step()
        except RuntimeError as exc:
            # A collective broken by a rank that stopped: that rank says why.
            if self.ranks.distributed and another_rank_failed():
                raise PeerStoppedError(f"rank {self.ranks.rank}: another rank stopped at step {self.step + 1}") from exc
            raise
        finally:
            close = getattr(self.loader, "close", None)  # a generator's DataLoader workers stop now
            if close is not None:
                close()
            for hook in self.hooks:
                hook.after_train()

    def run_step(self, batch: dict) -> StepResult:
        """One optimisation step on a batch.

        Raises:
            HaposeError: the loss is not finite: because the batch's points or GT poses are (a
                damaged store, named with the windows that hold them), else the run diverged.
        """
        import torch

        from hapose.model.loss import pose_loss

        inputs = batch["scans"].inputs(self.device)
        gt = batch["poses"].to(self.device, non_blocking=True)
        with torch.autocast(device_type=self.device, dtype=self.amp_dtype, enabled=self.use_amp):
            pred = self.network(**inputs)
        loss, parts = pose_loss(pred, gt, self.loss_cfg)
        self.optimizer.zero_grad(set_to_none=True)
        self.scaler.scale(loss).backward()
        self.scaler.unscale_(self.optimizer)
        grad_norm = torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.grad_clip)
        self.scaler.step(self.optimizer)
        self.scaler.update()
        self.scheduler.step()
        value, translation, rotation = float(loss.detach()), parts["translation"], parts["rotation"]
        if self.ranks.distributed:
            value, translation, rotation = all_mean([value, translation, rotation], self.device)
        if not math.isfinite(value):
            bad = _nonfinite_inputs(batch, inputs, gt)
            if self.ranks.distributed:  # every rank is here (the mean is not finite): all name the same windows
                bad = next((b for b in all_gather(bad) if b), "")
            if bad:
                raise HaposeError(
                    f"training step {self.step + 1}: the loss is {value} because {bad} of {self.source}; "
                    f"check the store with 'hapose inspect --verify {self.source}' and rebuild those sequences "
                    "with 'hapose preprocess --overwrite --sequences ...'"
                )
            raise HaposeError(
                f"training diverged at step {self.step + 1} (loss {value}); lower train.lr or raise warmup_steps"
            )
        return StepResult(value, translation, rotation, float(grad_norm), self.scheduler.get_last_lr()[0],
                          int(gt.shape[0]) * self.ranks.world_size)

    def rng_states(self) -> list | None:
        """Every rank's torch RNG state, in rank order (a collective: every rank calls it at the
        same step); None for a single process, whose state :meth:`state_dict` keeps alone."""
        import torch

        return all_gather(torch.get_rng_state()) if self.ranks.distributed else None

    def state_dict(self, rng_states: list | None = None) -> dict:
        """The trainer's part of a checkpoint: step, weights, optimiser, scheduler, scaler, RNG
        (with ``rng_states``, :meth:`rng_states` of a distributed run, also each rank's)."""
        import torch

        rng: dict[str, Any] = {"torch": torch.get_rng_state()}
        if rng_states is not None:
            rng["ranks"] = rng_states
        return {"step": self.step, "model": self.model.state_dict(), "optimizer": self.optimizer.state_dict(),
                "scheduler": self.scheduler.state_dict(), "scaler": self.scaler.state_dict(), "rng": rng}

    def load_state_dict(self, state: dict) -> None:
        """Continue from :meth:`state_dict`'s record (and each hook's) exactly."""
        import torch

        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.scheduler.load_state_dict(state["scheduler"])
        # A run of another device resumes too: a scaler that was off (CPU, bfloat16) saved nothing,
        # and the RNG state read onto a GPU goes back to the CPU generator it came from.
        if state["scaler"] or not self.scaler.is_enabled():
            self.scaler.load_state_dict(state["scaler"])
        # Rank r continues rank r's generator of the run it resumes; a rank that run did not have
        # keeps the one it was seeded with (see run_train).
        states = state["rng"].get("ranks") or [state["rng"]["torch"]]
        if self.ranks.rank < len(states):
            torch.set_rng_state(states[self.ranks.rank].cpu())
        self.step = int(state["step"])
        for hook in self.hooks:
            hook.load_state_dict(state)
