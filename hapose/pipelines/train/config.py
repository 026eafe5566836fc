"""The training run's config: the ``model`` section (:class:`hapose.model.ModelConfig`) and the
``train`` section (optimisation, data, augmentation, loss, bookkeeping)."""

from __future__ import annotations

import copy
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, ValidationError

from hapose.config import (
    StrictModel,
    apply_set_options,
    load_yaml_mapping,
    parse_set_options,
    preset_names,
    resolve_preset,
    set_option_error,
    validation_error,
)
from hapose.errors import ConfigError
from hapose.model.config import ModelConfig, flat_key_hint, from_flat_config, is_flat_config, is_mixed_config
from hapose.model.loss import LossConfig

logger = logging.getLogger(__name__)


class AugmentConfig(StrictModel):
    """Frame skipping (a higher apparent speed; stride 0 a stopped car), windows played backwards,
    one rotation about z per window, synthetic speed, synthetic turns and windows mirrored left to
    right (:mod:`hapose.pipelines.train.augment`)."""

    strides: tuple[Annotated[int, Field(ge=0)], ...] = Field((1, 2, 3), min_length=1)
    rotate_z: bool = True
    reverse: float = Field(0.0, ge=0, le=1, description="share of windows played backwards")
    speed: float = Field(0.0, ge=0, le=5, description="max synthetic forward speed added (m per scan); 0 = off")
    speed_fraction: float = Field(1.0, ge=0, le=1, description="share of windows given a synthetic speed")
    yaw_rate: float = Field(0.0, ge=0, le=0.5, description="max synthetic turn rate (rad per scan); 0 = off")
    yaw_fraction: float = Field(0.5, ge=0, le=1, description="share of windows given a synthetic turn")
    mirror: float = Field(0.0, ge=0, le=1, description="share of windows mirrored left to right (y negated)")

    @classmethod
    def off(cls) -> AugmentConfig:
        """No augmentation: consecutive scans as stored (validation, benchmarks)."""
        return cls(strides=(1,), rotate_z=False)


class TrainConfig(StrictModel):
    """Optimisation, data and bookkeeping of a training run."""

    steps: int = Field(100_000, ge=1)
    batch_size: int = Field(8, ge=1)
    lr: float = Field(3e-4, gt=0)
    weight_decay: float = Field(1e-4, ge=0)
    warmup_steps: int = Field(1_000, ge=0)
    min_lr_ratio: float = Field(0.05, ge=0, le=1)
    grad_clip: float = Field(1.0, gt=0)
    ema_decay: float = Field(
        0.0, ge=0, lt=1,
        description="exponential moving average of the weights (with a warm-up, see ema_decay_at), used for "
        "validation and prediction; 0 = off",
    )
    amp: bool = True
    seed: int = 0
    num_workers: int = Field(4, ge=0)
    log_every: int = Field(20, ge=1)
    val_every: int = Field(1_000, ge=1)
    checkpoint_every: int = Field(1_000, ge=1)
    val_sequences: tuple[str, ...] = ()
    train_sequences: tuple[str, ...] | None = None
    val_windows: int = Field(100, ge=1, description="windows per validation sequence")
    augment: AugmentConfig = AugmentConfig()
    loss: LossConfig = LossConfig()
    device: Literal["auto", "cpu", "cuda"] = "auto"


class RunConfig(StrictModel):
    """Everything a run is made of; ``RUN_DIR/config.yaml`` holds it resolved."""

    model: ModelConfig = ModelConfig()
    train: TrainConfig = TrainConfig()


def _deep_merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = v
    return out


def _model_section(data: dict, source: str) -> dict:
    """``data`` with its ``model`` section in sections: a flat one (a run folder's config.yaml
    from before the sections) is translated, with a warning; one that mixes both forms is refused.
    """
    model = data.get("model")
    if model is None:
        return data
    if not isinstance(model, dict):
        raise ConfigError(f"{source}: model must be a mapping of model options, found {type(model).__name__}")
    if is_mixed_config(model):
        raise ConfigError(f"{source}: {flat_key_hint(model)} (the model config has sections; see docs/training.md)")
    if not is_flat_config(model):
        return data
    sections = from_flat_config(model)
    logger.warning("%s: the flat model config of earlier versions, read as %s (docs/training.md#older-names)",
                   source, sections)
    return {**data, "model": sections}


def _flat_set_hint(key: str) -> str | None:
    """For a ``--set`` key of the flat model config of earlier versions: where it is now."""
    parts = key.split(".")
    if len(parts) == 2 and parts[0] == "model":
        hint = flat_key_hint({parts[1]: None})
        return f"{hint} (the model config has sections; see docs/training.md)" if hint else None
    return None


def parse_run_set_options(set_options: Sequence[str]) -> list[tuple[tuple[str, ...], object]]:
    """``--set`` options (``train.lr=3e-4``, ``model.attention.point_heads=2``) as key paths of
    the ``model`` and ``train`` sections and their values (:func:`hapose.config.parse_set_options`).

    Raises:
        ConfigError: an item that is not ``KEY=VALUE``, a key that is no option (naming what its
            section has, or the new place of a flat name of earlier versions), a value that is not YAML.
    """
    return parse_set_options(set_options, RunConfig, hint=_flat_set_hint)


def load_run_config(
    preset: str = "cpu",
    config_file: str | Path | None = None,
    overrides: dict | None = None,
    set_options: Sequence[str] = (),
) -> RunConfig:
    """The preset's ``model`` and ``train`` sections, then a YAML file's, then ``--set``
    options (``set_options``: ``KEY=VALUE``, see :func:`parse_run_set_options`), then explicit
    overrides (``hapose train``'s ``--steps``, ``--val-sequences``, ``--device``).

    Raises:
        ConfigError: a name that is no training preset (a preprocessing preset is told where it
            goes), a file without those sections, an unknown key or a bad value (a bad
            ``--set`` named as such), or a model section that mixes the flat names of earlier
            versions with sections (a wholly flat one, as in a run folder's config.yaml of those
            versions, is translated).
    """
    path = resolve_preset(preset, "train")
    data = load_yaml_mapping(path)
    if "model" not in data or "train" not in data:
        raise ConfigError(
            f"{path} has no model and train sections; training presets: {', '.join(preset_names('train'))}"
        )
    merged = {"model": data["model"], "train": data["train"]}
    sources = [str(path)]
    if config_file is not None:
        cpath = resolve_preset(config_file)
        extra = load_yaml_mapping(cpath)
        if "model" in extra or "train" in extra:
            extra = {k: v for k, v in extra.items() if k in ("model", "train")}
        merged = _deep_merge(merged, _model_section(extra, str(cpath)))
        sources.append(str(cpath))
    given = parse_run_set_options(set_options)
    try:
        return RunConfig.model_validate(_deep_merge(apply_set_options(merged, given), overrides or {}))
    except ValidationError as exc:
        if given:
            try:
                RunConfig.model_validate(_deep_merge(merged, overrides or {}))
            except ValidationError:
                pass  # the files' own error
            else:
                raise set_option_error(set_options, exc) from None
        raise validation_error(" + ".join(sources), exc) from None
