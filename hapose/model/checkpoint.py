"""Checkpoint files: what ``hapose train`` writes and ``hapose predict`` reads.

A checkpoint is a ``torch.save`` dict: ``format`` (``"hapose-checkpoint"``), ``format_version``,
``hapose_version``, ``config`` (the run's resolved ``model`` and ``train`` sections),
``store_fingerprint``, ``preprocess_config`` and ``channels`` (the training store's, which
``hapose predict`` compares with its store's; checkpoints written before they were recorded lack
them), ``set_options`` (the ``hapose train --set`` options of the run that wrote it; absent
before they existed), ``step``, ``model`` (the weights), ``ema`` (the weights' moving average,
or None) and the trainer's state (``optimizer``, ``scheduler``, ``scaler``, ``rng``).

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
# The model that ships inside the package (docs/model_card.md); hapose predict's default.
BUNDLED_NAME = "hapose-cpu-v1.pt"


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


def bundled_checkpoint():
    """The bundled model's file, as an :mod:`importlib.resources` resource of ``hapose.model``."""
    from importlib.resources import files

    return files("hapose.model").joinpath("pretrained", BUNDLED_NAME)


def read_bundled_checkpoint(device: str = "cpu") -> tuple[dict, str]:
    """The bundled model's checkpoint dict and its file's ``sha256:...`` digest.

    Raises:
        CheckpointNotFoundError: this install of hapose lacks the file.
    """
    import hashlib
    from importlib.resources import as_file

    res = bundled_checkpoint()
    if not res.is_file():
        raise CheckpointNotFoundError(
            f"the bundled model {BUNDLED_NAME} is missing from this hapose install ({res}); reinstall hapose, "
            "or pass --checkpoint FILE"
        )
    with as_file(res) as path:
        ckpt = read_checkpoint(path, device)
        digest = "sha256:" + hashlib.sha256(Path(path).read_bytes()).hexdigest()
    return ckpt, digest


def export_for_inference(src: str | Path, dst: str | Path) -> Path:
    """Write ``src``'s checkpoint without the trainer's state: its inference weights (the moving
    average when there is one) as ``model``, its config, training store's preprocessing and
    step. What ships as the bundled model; ``hapose train --resume`` cannot continue from it."""
    ckpt = read_checkpoint(src)
    keep = ("hapose_version", "config", "store_fingerprint", "preprocess_config", "channels", "step")
    state = {k: ckpt[k] for k in keep if k in ckpt}
    state.update(model={k: v.clone() for k, v in inference_weights(ckpt).items()}, ema=None, inference_only=True)
    return write_checkpoint(dst, state)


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
