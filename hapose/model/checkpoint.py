"""Checkpoint files: what ``hapose train`` writes and ``hapose predict`` reads.

A checkpoint is a ``torch.save`` dict: ``format`` (``"hapose-checkpoint"``), ``format_version``,
``hapose_version``, ``config`` (the run's resolved ``model`` and ``train`` sections),
``store_fingerprint``, ``preprocess_config`` and ``channels`` (the training store's, which
``hapose predict`` compares with its store's; checkpoints written before they were recorded lack
them), ``step``, ``model`` (the weights), ``ema`` (the weights' moving average, or None) and the
trainer's state (``optimizer``, ``scheduler``, ``scaler``, ``rng``).

Version 1 (before the model config had sections) held a flat ``model`` config; reading
translates it (:func:`hapose.model.config.from_flat_config`), and its weights load as they are.
"""

from __future__ import annotations

import os
from pathlib import Path

from pydantic import ValidationError

from hapose.config import validation_error
from hapose.errors import CheckpointError, CheckpointNotFoundError
from hapose.model.config import ModelConfig, from_flat_config

FORMAT = "hapose-checkpoint"
FORMAT_VERSION = 2


def read_checkpoint(path: str | Path, device: str = "cpu") -> dict:
    """A checkpoint file's dict, its config in the current form.

    Raises:
        CheckpointNotFoundError: no file at ``path``.
        CheckpointError: not a torch file, not a hapose checkpoint, a newer format, or a model
            config this hapose cannot build.
    """
    import torch

    path = Path(path)
    if not path.exists():
        raise CheckpointNotFoundError(f"{path} does not exist; expected a checkpoint written by 'hapose train'")
    if not path.is_file():
        raise CheckpointError(f"{path} is a directory; expected a checkpoint file written by 'hapose train'")
    try:
        ckpt = torch.load(path, map_location=device, weights_only=False)
    except Exception as exc:
        raise CheckpointError(f"{path} is not a readable torch checkpoint ({exc.__class__.__name__})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a hapose checkpoint")
    version = int(ckpt.get("format_version", 1))
    if version > FORMAT_VERSION:
        raise CheckpointError(
            f"{path} has checkpoint format {version}; this hapose reads up to {FORMAT_VERSION}: upgrade hapose"
        )
    if version == 1:
        ckpt["config"] = {**ckpt["config"], "model": from_flat_config(ckpt["config"]["model"])}
        ckpt["format_version"] = FORMAT_VERSION
    try:
        ModelConfig.model_validate(ckpt["config"]["model"])
    except ValidationError as exc:
        raise CheckpointError(str(validation_error(f"{path}: model config", exc))) from None
    return ckpt


def write_checkpoint(path: str | Path, state: dict) -> Path:
    """Write a checkpoint atomically (a temporary file renamed over ``path``), stamped with the
    format and its version."""
    import torch

    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    torch.save({"format": FORMAT, "format_version": FORMAT_VERSION, **state}, tmp)
    os.replace(tmp, path)
    return path


def model_config(ckpt: dict) -> ModelConfig:
    """The network config of a checkpoint read by :func:`read_checkpoint`."""
    return ModelConfig.model_validate(ckpt["config"]["model"])


def inference_weights(ckpt: dict) -> dict:
    """The state dict to predict with: the moving average when the run kept one, else the raw
    weights."""
    ema = ckpt.get("ema")
    if not ema:
        return ckpt["model"]
    # AveragedModel keeps the network under "module." plus its own update counter.
    return {k[len("module."):]: v for k, v in ema.items() if k.startswith("module.")}


def load_model(ckpt: dict, device: str = "cpu"):
    """The network of a checkpoint read by :func:`read_checkpoint`, its inference weights in
    place, in eval mode."""
    from hapose.model.network import HAPoseNet

    model = HAPoseNet(model_config(ckpt)).to(device)
    model.load_state_dict(inference_weights(ckpt))
    return model.eval()
