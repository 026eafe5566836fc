"""Presets as the commands that read them resolve them (``hapose config show``, ``hapose config list``)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from hapose.config import PRESET_KINDS, full_dump, load_yaml_mapping, preset_kinds, resolve_preset


@dataclass(frozen=True)
class ResolvedPreset:
    """A preset or YAML file with every key filled in.

    Attributes:
        path: the YAML file.
        kinds: the keys of :data:`hapose.config.PRESET_KINDS` it was resolved as (``preprocess``
            and/or ``train``).
        sections: ``{"preprocess": {...}}`` and/or ``{"model": {...}, "train": {...}}``, every field
            of the pydantic models at its resolved value (JSON values, field order); usable as a
            ``--config`` file again.
    """

    path: Path
    kinds: tuple[str, ...]
    sections: dict


def resolve_preset_config(name_or_path: str | Path) -> ResolvedPreset:
    """Resolve a preset (``fast``, ``cpu``, ``paper``) or YAML file as each command that reads it.

    A file with ``model:`` or ``train:`` is a training config (``hapose train --preset FILE``; it
    needs both); one with ``preprocess:``, or with neither (read as the section itself, as
    ``hapose preprocess --config`` does), a preprocessing config. ``paper`` is both.

    Raises:
        ConfigError: neither a file nor a preset, or a config its command refuses (an unknown key,
            a bad value, a training file without both sections).
    """
    from hapose.pipelines.train.config import load_run_config
    from hapose.preprocess.config import load_preprocess_config

    path = resolve_preset(name_or_path)
    data = load_yaml_mapping(path)
    training = "model" in data or "train" in data
    kinds: list[str] = []
    sections: dict = {}
    if "preprocess" in data or not training:
        sections["preprocess"] = full_dump(load_preprocess_config(str(path)))
        kinds.append("preprocess")
    if training:
        sections.update(full_dump(load_run_config(str(path))))
        kinds.append("train")
    return ResolvedPreset(path, tuple(kinds), sections)


def preset_commands(name: str, kinds: tuple[str, ...]) -> list[str]:
    """The command lines that take preset ``name`` of these kinds (``hapose train --preset cpu``)."""
    return [f"{PRESET_KINDS[k].option} {name}" for k in kinds]


def list_presets() -> list[tuple[str, tuple[str, ...], list[str]]]:
    """Every preset: ``(name, kinds, command lines)``, by name."""
    return [(name, kinds, preset_commands(name, kinds)) for name, kinds in preset_kinds().items()]
