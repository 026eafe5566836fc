"""Shared config plumbing: strict pydantic models and YAML loading with one-line errors."""

from __future__ import annotations

import copy
import hashlib
import json
import re
import types
import typing
from collections.abc import Callable, Sequence
from dataclasses import dataclass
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


@dataclass(frozen=True)
class PresetKind:
    """What a preset is for: the command that reads it and the top-level sections it needs.

    Attributes:
        name: how messages call it (``preprocessing``).
        sections: the top-level keys a preset of this kind holds (all of them).
        option: the command line that takes it (``hapose preprocess --config``).
    """

    name: str
    sections: tuple[str, ...]
    option: str


#: The kinds of preset, by the command they belong to. A preset is of every kind whose sections it
#: holds: ``paper`` is both (the seed paper's preprocessing, and its network and trainer).
PRESET_KINDS = {
    "preprocess": PresetKind("preprocessing", ("preprocess",), "hapose preprocess --config"),
    "train": PresetKind("training", ("model", "train"), "hapose train --preset"),
}


def preset_kinds() -> dict[str, tuple[str, ...]]:
    """Every preset in :data:`PRESET_DIR` (by name, sorted) -> the keys of :data:`PRESET_KINDS`
    it belongs to, read from its top-level sections."""
    out = {}
    for path in sorted(PRESET_DIR.glob("*.yaml"), key=lambda p: p.stem):
        data = load_yaml_mapping(path)
        out[path.stem] = tuple(k for k, kind in PRESET_KINDS.items() if all(s in data for s in kind.sections))
    return out


def preset_names(kind: str | None = None) -> list[str]:
    """The presets (sorted), or those of one kind (``"preprocess"``, ``"train"``)."""
    return [name for name, kinds in preset_kinds().items() if kind is None or kind in kinds]


def resolve_preset(name_or_path: str | Path, kind: str | None = None) -> Path:
    """A preset name (``paper``, ``fast``) or a YAML path -> the YAML file's path.

    Args:
        name_or_path: a YAML file (taken as it is: its caller checks its sections) or a preset name.
        kind: the key of :data:`PRESET_KINDS` the caller reads, or None for any preset. A preset
            of another kind is refused, naming the command it belongs to, and the presets an
            unknown name is told of are those of this kind.

    Raises:
        ConfigError: neither a file nor a preset (of ``kind``).
    """
    candidate = Path(name_or_path).expanduser()
    if candidate.is_file():
        return candidate
    preset = PRESET_DIR / f"{name_or_path}.yaml"
    if kind is None:
        if preset.is_file():
            return preset
        raise ConfigError(
            f"{name_or_path} is neither a YAML file nor a preset; presets: {', '.join(preset_names())}"
        )
    wanted = PRESET_KINDS[kind]
    own = ", ".join(preset_names(kind))
    kinds = preset_kinds().get(str(name_or_path)) if preset.is_file() else None
    if kinds is not None and kind in kinds:
        return preset
    if kinds:
        other = PRESET_KINDS[kinds[0]]
        raise ConfigError(
            f"{name_or_path} is a {other.name} preset ('{other.option} {name_or_path}'), not a {wanted.name} "
            f"one; {wanted.name} presets: {own}"
        )
    raise ConfigError(f"{name_or_path} is neither a YAML file nor a {wanted.name} preset; {wanted.name} presets: {own}")


def load_yaml_mapping(path: Path) -> dict:
    """A YAML file's top-level mapping; ``ConfigError`` for invalid YAML or another type."""
    try:
        data = yaml.safe_load(Path(path).read_text()) or {}
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path} is not valid YAML: {exc}".replace("\n", " ")) from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path} must hold a mapping of config keys, found {type(data).__name__}")
    return data


def load_section(
    model: type[M], name_or_path: str | Path, section: str | None = None, kind: str | None = None
) -> M:
    """Load and validate one config model from a YAML file or preset.

    Args:
        model: the pydantic model to build.
        name_or_path: a preset name or a YAML path.
        section: the top-level key holding this model's values; ``None`` for the whole file.
            A file without that key is read as the section itself.
        kind: the kind of preset a name must be (:func:`resolve_preset`).
    """
    path = resolve_preset(name_or_path, kind)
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


def full_dump(model: BaseModel) -> dict:
    """Every field of a config, nested sections included, in field order, as JSON values.

    ``model_dump`` may leave a field out (a serializer keeps fingerprints of older configs: see
    ``PaddingConfig``); this one shows every key a reader can set.
    """
    from pydantic_core import to_jsonable_python

    dumped = model.model_dump(mode="json")
    out = {}
    for name in type(model).model_fields:
        value = getattr(model, name)
        if isinstance(value, BaseModel):
            out[name] = full_dump(value)
        else:
            out[name] = dumped[name] if name in dumped else to_jsonable_python(value)
    return out


# YAML 1.1 (PyYAML) reads 3e-4 as a string; a number written so is meant as one.
_EXPONENT = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+$")


def _section_model(annotation) -> type[BaseModel] | None:
    """The config model a field holds (``CrossScanConfig | None`` -> ``CrossScanConfig``), or None."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        for arg in typing.get_args(annotation):
            found = _section_model(arg)
            if found is not None:
                return found
    return None


def _holds_strings(annotation) -> bool:
    """Whether a field holds text (``str``, ``tuple[str, ...]``, optional or not): sequence names
    such as 07 stay text, which YAML would read as the number 7."""
    if annotation is str:
        return True
    args = [a for a in typing.get_args(annotation) if a is not type(None) and a is not Ellipsis]
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        return any(_holds_strings(a) for a in args)
    return origin in (tuple, list) and bool(args) and all(a is str for a in args)


def _set_value(text: str, annotation):
    """A ``--set`` value: YAML (a scalar, ``[a, b]``, ``null``), as text where the field is text."""
    if _holds_strings(annotation):
        if text.strip() in ("", "null", "~"):
            return None
        return yaml.load(text, Loader=yaml.BaseLoader)  # every scalar a string
    return _exponents_as_numbers(yaml.safe_load(text))


def _exponents_as_numbers(value):
    if isinstance(value, list):
        return [_exponents_as_numbers(v) for v in value]
    if isinstance(value, str) and _EXPONENT.match(value.strip()):
        return float(value)
    return value


def parse_set_options(
    items: Sequence[str], model: type[BaseModel], hint: Callable[[str], str | None] | None = None
) -> list[tuple[tuple[str, ...], object]]:
    """``--set KEY=VALUE`` options as ``(key path, value)`` pairs, each key checked against
    ``model``'s fields (:func:`apply_set_options` sets them in order).

    Args:
        items: ``section.key=value`` strings: dotted keys, YAML values (``3e-4`` a number, ``[1, 2]``
            a list, ``null`` None), text as it is for a field of text (sequence names: ``07``).
        model: the config model the keys belong to.
        hint: given an unknown dotted key, a line saying where it went (an old name), or None.

    Raises:
        ConfigError: an item without ``=``, a key that is no field (naming the section's
            fields), a key below a field that is a value, or a value that is not YAML.
    """
    out = []
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ConfigError(f"--set {item}: expected KEY=VALUE with a dotted key, e.g. --set train.lr=3e-4")
        parts = tuple(key.split("."))
        section: type[BaseModel] | None = model
        for depth, part in enumerate(parts):
            where = ".".join(parts[: depth + 1])
            if section is None:
                raise ConfigError(f"--set {item}: {'.'.join(parts[:depth])} is a value, not a section of keys")
            field = section.model_fields.get(part)
            if field is None:
                said = hint(where) if hint else None
                if said:
                    raise ConfigError(f"--set {item}: {said}")
                within = ".".join(parts[:depth]) or "the config"
                raise ConfigError(
                    f"--set {item}: unknown key {where}; {within} has: {', '.join(section.model_fields)}"
                )
            if depth == len(parts) - 1:
                try:
                    out.append((parts, _set_value(text, field.annotation)))
                except yaml.YAMLError:
                    raise ConfigError(f"--set {item}: {text!r} is not a YAML value") from None
            section = _section_model(field.annotation)
    return out


def apply_set_options(data: dict, parsed: Sequence[tuple[tuple[str, ...], object]]) -> dict:
    """A copy of a config mapping with :func:`parse_set_options`' pairs set in order: a later
    one of a key wins, and a key below a section that is None (off) or absent starts it empty
    (its defaults)."""
    out = copy.deepcopy(data)
    for parts, value in parsed:
        node = out
        for part in parts[:-1]:
            if not isinstance(node.get(part), dict):
                node[part] = {}
            node = node[part]
        node[parts[-1]] = copy.deepcopy(value)
    return out


def set_option_error(items: Sequence[str], exc: ValidationError) -> ConfigError:
    """The one line for a validation error that ``--set`` options caused, naming the last item
    whose key lies at, under or above the error's place (``--set train.lr=-1: train.lr: Input
    should be greater than 0``), or all of them when none does."""
    err = exc.errors()[0]
    where = ".".join(str(p) for p in err["loc"] if not isinstance(p, int))
    for item in reversed(list(items)):
        key = item.partition("=")[0].strip()
        if where and (key == where or key.startswith(where + ".") or where.startswith(key + ".")):
            return validation_error(f"--set {item}", exc)
    return validation_error(" ".join(f"--set {item}" for item in items), exc)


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
