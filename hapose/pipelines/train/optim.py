"""The optimiser: AdamW with weight decay on the weight matrices and kernels only."""

from __future__ import annotations

from typing import TYPE_CHECKING

from hapose.pipelines.train.config import TrainConfig

if TYPE_CHECKING:
    from torch import nn


def decay_groups(model: nn.Module) -> tuple[list[nn.Parameter], list[nn.Parameter]]:
    """The parameters ``(decayed, not_decayed)``, in ``model.parameters()`` order.

    Decayed: the weights of linear maps, convolutions and attention projections. Not decayed:
    biases, normalisation scales and shifts, embeddings (the scans' position vectors).
    """
    from torch import nn

    weighted = (nn.Linear, nn.Conv1d, nn.Conv2d, nn.MultiheadAttention)
    decayed_ids: set[int] = set()
    for module in model.modules():
        if isinstance(module, weighted):
            for name, p in module.named_parameters(recurse=False):
                if not name.endswith("bias"):
                    decayed_ids.add(id(p))
    decay: list[nn.Parameter] = []
    no_decay: list[nn.Parameter] = []
    for p in model.parameters():
        (decay if id(p) in decayed_ids else no_decay).append(p)
    return decay, no_decay


def build_optimizer(model, cfg: TrainConfig):
    """AdamW over :func:`decay_groups` and its scheduler (:func:`~hapose.pipelines.train.schedule.lr_factor`)."""
    import torch

    from hapose.pipelines.train.schedule import lr_factor

    decay, no_decay = decay_groups(model)
    opt = torch.optim.AdamW(
        [{"params": decay, "weight_decay": cfg.weight_decay}, {"params": no_decay, "weight_decay": 0.0}], lr=cfg.lr
    )
    return opt, torch.optim.lr_scheduler.LambdaLR(opt, lambda s: lr_factor(s, cfg))


def restart_schedule(optimizer, scheduler) -> None:
    """Set the learning rate of ``scheduler``'s current step from its own function.

    A scheduler restored from a checkpoint keeps its step, but the optimiser's rate is the one the
    checkpoint's schedule gave; after this, a run resumed with another ``train.steps`` follows the
    schedule of its new length from that step on (for the same length the rate is unchanged).
    """
    step = scheduler.last_epoch
    for group, base, fn in zip(optimizer.param_groups, scheduler.base_lrs, scheduler.lr_lambdas):
        group["lr"] = base * fn(step)
    scheduler._last_lr = [group["lr"] for group in optimizer.param_groups]
