"""Shared config plumbing: strict pydantic models and YAML loading with one-line errors."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError

from hapose.errors import ConfigError

PRESET_DIR = Path(__file__).parent / "configs"

M = TypeVar("M", bound=BaseModel)


class StrictModel(BaseModel):
    """A config section: unknown keys are errors, values are validated on assignment."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, frozen=True)


def config_fingerprint(model: BaseModel) -> str:
    """A stable hash of a config's resolved values (key order and formatting do not matter)."""
    text = json.dumps(model.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))
    return "sha256:" + hashlib.sha256(text.encode()).hexdigest()


def resolve_preset(name_or_path: str | Path) -> Path:
    """A preset name (``paper``, ``fast``) or a YAML path -> the YAML file's path."""
    candidate = Path(name_or_path).expanduser()
    if candidate.is_file():
        return candidate
    preset = PRESET_DIR / f"{name_or_path}.yaml"
    if preset.is_file():
        return preset
    names = sorted(p.stem for p in PRESET_DIR.glob("*.yaml"))
    raise ConfigError(
        f"{name_or_path} is neither a YAML file nor a preset; presets: {', '.join(names)}"
    )


def load_yaml_mapping(path: Path) -> dict:
    """A YAML file's top-level mapping; ``ConfigError`` for invalid YAML or another type."""
    try:
        data = yaml.safe_load(Path(path).read_text()) or {}
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path} is not valid YAML: {exc}".replace("\n", " ")) from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path} must hold a mapping of config keys, found {type(data).__name__}")
    return data


def load_section(model: type[M], name_or_path: str | Path, section: str | None = None) -> M:
    """Load and validate one config model from a YAML file or preset.

    Args:
        model: the pydantic model to build.
        name_or_path: a preset name or a YAML path.
        section: the top-level key holding this model's values; ``None`` for the whole file.
            A file without that key is read as the section itself.
    """
    path = resolve_preset(name_or_path)
    data = load_yaml_mapping(path)
    if section is not None and section in data:
        data = data[section]
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise validation_error(str(path), exc) from None


def validation_error(source: str, exc: ValidationError) -> ConfigError:
    """One line for a pydantic error: ``SOURCE: key.path: message`` (its first error)."""
    err = exc.errors()[0]
    where = ".".join(str(p) for p in err["loc"]) or "(top level)"
    return ConfigError(f"{source}: {where}: {err['msg']}")


def flatten(mapping: dict, prefix: str = "") -> dict:
    """Nested sections as dotted keys: ``{"a": {"b": 1}}`` -> ``{"a.b": 1}``."""
    out = {}
    for key, value in mapping.items():
        if isinstance(value, dict):
            out.update(flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def dump_yaml(model: BaseModel) -> str:
    """The resolved config as YAML, for run folders."""
    return yaml.safe_dump(model.model_dump(mode="json"), sort_keys=False)


def first_difference(old: dict, new: dict, old_name: str = "the store", prefix: str = "") -> str:
    """The first key path where two nested config dicts differ: ``"key is A in <old_name>, B now"``."""
    for key in sorted(set(old) | set(new)):
        va, vb = old.get(key, "<unset>"), new.get(key, "<unset>")
        if isinstance(va, dict) and isinstance(vb, dict):
            diff = first_difference(va, vb, old_name, f"{prefix}{key}.")
            if diff:
                return diff
        elif va != vb:
            return f"{prefix}{key} is {va!r} in {old_name}, {vb!r} now"
    return ""
