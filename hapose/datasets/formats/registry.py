"""The registry of drive formats: what ``--drive-format`` names, what :func:`~hapose.datasets.detect_format`
tries and what its messages list.

A format is a :class:`DriveFormat`: its name, a line saying what it reads, the options of
:func:`~hapose.datasets.open_drive` it takes, ``detect(path)`` and ``open(path, ...)``. It is
registered once, with :func:`register`; the formats hapose ships register in
:mod:`hapose.datasets.formats`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from hapose.datasets.drive import Drive

#: The options of :func:`~hapose.datasets.open_drive` a format may take (``--sequences``, ...).
OPTIONS = ("sequences", "name", "topic", "timestamps", "gt")


@dataclass(frozen=True)
class DriveFormat:
    """One drive layout hapose reads.

    Attributes:
        name: what ``--drive-format`` calls it (``kitti``).
        description: what it reads, for help texts and messages (``a folder of point clouds, ...``).
        options: the options of :func:`~hapose.datasets.open_drive` it takes, among :data:`OPTIONS`:
            ``sequences`` for a root of several sequences (its ``open`` checks the root itself), or
            ``name`` for a drive read as one sequence (:func:`~hapose.datasets.open_drive` checks
            the name, defaults it to ``00`` and checks that the path exists before ``open``).
        detect: ``detect(path)``: whether the drive at ``path`` (which exists) is in this format.
            It may raise :class:`~hapose.errors.InvalidDatasetError` for a path plainly meant as
            this format that cannot be read as given (a ROS 2 bag's storage file).
        open: ``open(path, *, skip_bad_scans, **options)`` -> the drive's validated sequences
            (:class:`~hapose.datasets.drive.Drive`), with ``options`` those named in ``options``.
        priority: the order :func:`~hapose.datasets.detect_format` tries formats in, lowest first
            (a layout told by a marker file before one told by any point cloud file).
    """

    name: str
    description: str
    options: tuple[str, ...]
    detect: Callable[[Path], bool]
    open: Callable[..., Sequence[Drive]]
    priority: int = 50

    def __post_init__(self) -> None:
        unknown = [o for o in self.options if o not in OPTIONS]
        if unknown or ("sequences" in self.options) == ("name" in self.options):
            raise ValueError(
                f"drive format {self.name!r}: options {self.options} must hold 'sequences' or 'name' (not both), "
                f"and only {', '.join(OPTIONS)}"
            )


_REGISTRY: dict[str, DriveFormat] = {}


def register(fmt: DriveFormat) -> DriveFormat:
    """Add a format to the ones hapose reads (after those registered before it, in messages).

    Raises:
        ValueError: a format of that name is registered already.
    """
    if fmt.name in _REGISTRY:
        raise ValueError(f"a drive format named {fmt.name!r} is registered already")
    _REGISTRY[fmt.name] = fmt
    return fmt


def registered() -> tuple[DriveFormat, ...]:
    """The formats, in the order they were registered (the order messages list them in)."""
    return tuple(_REGISTRY.values())


def lookup(name: str) -> DriveFormat | None:
    """The format called ``name``, or ``None``."""
    return _REGISTRY.get(name)


def by_priority() -> list[DriveFormat]:
    """The formats in the order :func:`~hapose.datasets.detect_format` tries them."""
    return sorted(_REGISTRY.values(), key=lambda f: f.priority)


def formats_line() -> str:
    """The formats for messages: ``kitti (the KITTI odometry layout, ...); folder (...); ...``."""
    return "; ".join(f"{f.name} ({f.description})" for f in _REGISTRY.values())


class _Descriptions(Mapping[str, str]):
    """Name -> description of every registered format, as the registry holds them now."""

    def __getitem__(self, name: str) -> str:
        return _REGISTRY[name].description

    def __iter__(self) -> Iterator[str]:
        return iter(_REGISTRY)

    def __len__(self) -> int:
        return len(_REGISTRY)

    def __repr__(self) -> str:
        return repr(dict(self))


#: What each ``--drive-format`` reads (name -> description), for help texts and messages.
FORMATS: Mapping[str, str] = _Descriptions()
