"""Checkpoint files: what ``hapose train`` writes and ``hapose predict`` reads.

A checkpoint is a ``torch.save`` dict: ``format`` (``"hapose-checkpoint"``), ``format_version``,
``hapose_version``, ``config`` (the run's resolved ``model`` and ``train`` sections),
``store_fingerprint``, ``preprocess_config`` and ``channels`` (the training store's, which
``hapose predict`` compares with its store's; checkpoints written before they were recorded lack
them), ``set_options`` (the ``hapose train --set`` options of the run that wrote it; absent
before they existed), ``step``, ``model`` (the weights), ``ema`` (the weights' moving average,
or None) and the trainer's state (``optimizer``, ``scheduler``, ``scaler``, ``rng``).

:func:`read_checkpoint` gives a :class:`Checkpoint`: the fields prediction and the API read, typed,
and the whole dict (``state``) for the trainer that resumes from it. Version 1 (before the model
config had sections) held a flat ``model`` config; reading translates it
(:func:`hapose.model.config.from_flat_config`), and its weights load as they are.

A checkpoint is data, not code: it is read with torch's restricted unpickler
(``weights_only=True``: tensors, containers and plain values, nothing that runs), and checked
whole before any work (its keys, its model config, its weights' names, shapes and values).
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pydantic import ValidationError

from hapose.config import validation_error
from hapose.errors import CheckpointError, CheckpointNotFoundError
from hapose.model.config import ModelConfig, from_flat_config

if TYPE_CHECKING:
    from importlib.resources.abc import Traversable

    from hapose.model.network import HAPoseNet

FORMAT = "hapose-checkpoint"
FORMAT_VERSION = 2
# The model that ships inside the package (docs/model_card.md); hapose predict's default.
BUNDLED_NAME = "hapose-cpu-v1.pt"


@dataclass(frozen=True)
class Checkpoint:
    """A checkpoint read by :func:`read_checkpoint` or :func:`read_bundled_checkpoint`.

    Attributes:
        state: the file's dict, its config in the current form (the trainer resumes from it).
        source: what ``run.json`` records as its origin: the path as given, or
            ``bundled:hapose-cpu-v1.pt``.
        label: how messages name it: the path, or ``the bundled model hapose-cpu-v1.pt``.
        sha256: the file's ``sha256:...`` digest (:func:`file_sha256`).
    """

    state: dict[str, Any]
    source: str
    label: str
    sha256: str

    @property
    def model_config(self) -> ModelConfig:
        """The network's config."""
        return ModelConfig.model_validate(self.state["config"]["model"])

    @property
    def config(self) -> dict[str, Any]:
        """The run's resolved config: its ``model`` and ``train`` sections, as JSON values."""
        return dict(self.state["config"])

    @property
    def step(self) -> int:
        """The training step it was written at."""
        return int(self.state["step"])

    @property
    def store_fingerprint(self) -> str:
        """The fingerprint of the store it was trained on."""
        return str(self.state["store_fingerprint"])

    @property
    def preprocess_config(self) -> dict[str, Any] | None:
        """The training store's preprocessing config; None for a checkpoint older than its record."""
        cfg = self.state.get("preprocess_config")
        return None if cfg is None else dict(cfg)

    @property
    def channels(self) -> list[str]:
        """The training store's channels; empty for a checkpoint older than their record."""
        return list(self.state.get("channels", []))

    @property
    def set_options(self) -> list[str]:
        """The ``hapose train --set`` options of the run that wrote it (empty before they were kept)."""
        return list(self.state.get("set_options") or [])

    @property
    def inference_weights(self) -> dict[str, Any]:
        """The state dict to predict with: the moving average when the run kept one, else the raw
        weights."""
        return inference_weights(self.state)

    def load_model(self, device: str = "cpu") -> HAPoseNet:
        """The network, its inference weights in place, in eval mode."""
        from hapose.model.network import HAPoseNet

        model = HAPoseNet(self.model_config).to(device)
        model.load_state_dict(self.inference_weights)
        return model.eval()


def inference_weights(state: dict[str, Any]) -> dict[str, Any]:
    """A checkpoint dict's state dict to predict with: the moving average (``ema``) when the run
    kept one, else the raw weights (``model``)."""
    ema = state.get("ema")
    if not ema:
        return dict(state["model"])
    # AveragedModel keeps the network under "module." plus its own update counter.
    return {k[len("module."):]: v for k, v in ema.items() if k.startswith("module.")}


def file_sha256(path: str | Path) -> str:
    """A file's ``sha256:...`` digest, read a MiB at a time."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return "sha256:" + h.hexdigest()


def read_checkpoint(path: str | Path, device: str = "cpu", *, source: str | None = None,
                    label: str | None = None) -> Checkpoint:
    """A checkpoint file, its config in the current form.

    Args:
        path: the file.
        device: where its tensors are mapped.
        source, label: its origin and its name in messages (:class:`Checkpoint`); default the path.

    Raises:
        CheckpointNotFoundError: no file at ``path``.
        CheckpointError: not a torch file, not a hapose checkpoint, a newer format, or a model
            config this hapose cannot build.
    """
    import torch

    given, path = str(path), Path(path)
    if not path.exists():
        raise CheckpointNotFoundError(f"{path} does not exist; expected a checkpoint written by 'hapose train'")
    if not path.is_file():
        raise CheckpointError(f"{path} is a directory; expected a checkpoint file written by 'hapose train'")
    try:
        # the restricted unpickler: a pickle that would call anything is refused, not run
        ckpt = torch.load(path, map_location=device, weights_only=True)
    except Exception as exc:
        raise CheckpointError(f"{path} is not a readable torch checkpoint ({_unreadable(path, exc)})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a hapose checkpoint")
    version = ckpt.get("format_version", 1)
    if not isinstance(version, int) or isinstance(version, bool):
        raise CheckpointError(f"{path} has format_version {version!r}; expected a whole number")
    if version > FORMAT_VERSION:
        raise CheckpointError(
            f"{path} has checkpoint format {version}; this hapose reads up to {FORMAT_VERSION}: upgrade hapose"
        )
    config = ckpt.get("config")
    if not isinstance(config, dict) or not isinstance(config.get("model"), dict):
        raise CheckpointError(f"{path} holds no model config (config.model); it is not a checkpoint 'hapose train' "
                              "wrote, or it is damaged")
    if version == 1:
        ckpt["config"] = {**config, "model": from_flat_config(config["model"])}
        ckpt["format_version"] = FORMAT_VERSION
    try:
        model_config = ModelConfig.model_validate(ckpt["config"]["model"])
    except ValidationError as exc:
        raise CheckpointError(str(validation_error(f"{path}: model config", exc))) from None
    _check_contents(path, ckpt, model_config)
    return Checkpoint(ckpt, given if source is None else source, given if label is None else label, file_sha256(path))


def _unreadable(path: Path, exc: Exception) -> str:
    """Why ``torch.load`` could not read ``path``, in words."""
    import pickle
    import zipfile

    if not zipfile.is_zipfile(path):
        return "not a file torch.save wrote"
    if isinstance(exc, pickle.UnpicklingError) and "weights_only" in str(exc).replace(" ", "_").lower():
        return ("it holds objects other than tensors and plain values, which hapose does not load: a checkpoint "
                "is data, not code")
    return exc.__class__.__name__


def _check_contents(path: Path, ckpt: dict[str, Any], model_config: ModelConfig) -> None:
    """What prediction and training read besides the config: ``step``, ``store_fingerprint``, and
    weights of the network the config builds, finite.

    Raises:
        CheckpointError: one of them missing or wrong, naming it.
    """
    import torch

    from hapose.model.network import HAPoseNet

    step = ckpt.get("step")
    if not isinstance(step, int) or isinstance(step, bool) or step < 0:
        raise CheckpointError(f"{path} has step {step!r}; expected the training step it was written at, a whole "
                              "number >= 0")
    if not isinstance(ckpt.get("store_fingerprint"), str):
        raise CheckpointError(f"{path} records no store_fingerprint (the training store's); it is damaged")
    weights = inference_weights(ckpt) if isinstance(ckpt.get("model"), dict) else None
    if not weights or not all(isinstance(v, torch.Tensor) for v in weights.values()):
        raise CheckpointError(f"{path} holds no weights (model: a state dict of tensors); it is damaged")
    with torch.device("meta"):  # shapes only, no memory
        expected = HAPoseNet(model_config).state_dict()
    missing = sorted(set(expected) - set(weights))
    unexpected = sorted(set(weights) - set(expected))
    if missing or unexpected:
        what = f"lacks {missing[0]}" if missing else f"has {unexpected[0]}, which its network does not"
        raise CheckpointError(f"{path}: its weights do not fit its model config ({what}; "
                              f"{len(missing)} missing, {len(unexpected)} unexpected)")
    for name, tensor in expected.items():
        got = weights[name]
        if tuple(got.shape) != tuple(tensor.shape):
            raise CheckpointError(f"{path}: weight {name} has shape {tuple(got.shape)}; its model config makes it "
                                  f"{tuple(tensor.shape)}")
        if got.is_floating_point() and not bool(torch.isfinite(got).all()):
            raise CheckpointError(f"{path}: weight {name} holds NaN or infinite values; the checkpoint is damaged "
                                  "(a run that diverged?)")


def bundled_checkpoint() -> Traversable:
    """The bundled model's file, as an :mod:`importlib.resources` resource of ``hapose.model``."""
    from importlib.resources import files

    return files("hapose.model") / "pretrained" / BUNDLED_NAME


def read_bundled_checkpoint(device: str = "cpu") -> Checkpoint:
    """The bundled model's checkpoint (docs/model_card.md).

    Raises:
        CheckpointNotFoundError: this install of hapose lacks the file.
    """
    from importlib.resources import as_file

    res = bundled_checkpoint()
    if not res.is_file():
        raise CheckpointNotFoundError(
            f"the bundled model {BUNDLED_NAME} is missing from this hapose install ({res}); reinstall hapose, "
            "or pass --checkpoint FILE"
        )
    with as_file(res) as path:
        return read_checkpoint(path, device, source=f"bundled:{BUNDLED_NAME}",
                               label=f"the bundled model {BUNDLED_NAME}")


def load_checkpoint(path: str | Path | None, device: str = "cpu") -> Checkpoint:
    """``path``'s checkpoint (:func:`read_checkpoint`), or the bundled model's for None."""
    return read_bundled_checkpoint(device) if path is None else read_checkpoint(path, device)


def export_for_inference(src: str | Path, dst: str | Path) -> Path:
    """Write ``src``'s checkpoint without the trainer's state: its inference weights (the moving
    average when there is one) as ``model``, its config, training store's preprocessing and
    step. What ships as the bundled model; ``hapose train --resume`` cannot continue from it."""
    ckpt = read_checkpoint(src)
    keep = ("hapose_version", "config", "store_fingerprint", "preprocess_config", "channels", "step")
    state = {k: ckpt.state[k] for k in keep if k in ckpt.state}
    state.update(model={k: v.clone() for k, v in ckpt.inference_weights.items()}, ema=None, inference_only=True)
    return write_checkpoint(dst, state)


def write_checkpoint(path: str | Path, state: dict[str, Any]) -> Path:
    """Write a checkpoint atomically (a temporary file renamed over ``path``), stamped with the
    format and its version."""
    import torch

    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    torch.save({"format": FORMAT, "format_version": FORMAT_VERSION, **state}, tmp)
    os.replace(tmp, path)
    return path
