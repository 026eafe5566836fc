"""``--drive-format``, the drive layout option of ``preprocess``, ``map`` and ``render``
(``baseline`` declares its own), and ``--format``, its deprecated name there: still read, with one
warning line on stderr. (In ``predict``, ``baseline`` and ``evaluate``, ``--format`` is the old
name of ``--pose-format``, another option.)"""

from __future__ import annotations

from typing import Any

import typer

from hapose.cli.common import renamed_option

#: The formats of :mod:`hapose.datasets.formats`' registry (a test keeps the two the same; the
#: registry is not imported here, so that ``hapose --help`` stays quick).
DRIVE_FORMAT_HELP = "kitti, folder or rosbag (docs/drives.md); default: told from the layout."


def drive_format_option() -> Any:
    """The ``--drive-format`` option."""
    return typer.Option(None, "--drive-format", help=DRIVE_FORMAT_HELP)


def deprecated_format_option(*short: str) -> Any:
    """``--format`` (and ``short`` names, ``-f``) for the drive layout, hidden from the help."""
    return typer.Option(None, "--format", *short, hidden=True, help="Deprecated: use --drive-format.")


def resolve_drive_format(given: str | None, deprecated: str | None) -> str | None:
    """The drive layout asked for: ``--drive-format``, else the deprecated ``--format`` (one warning
    line on stderr when it is used; :func:`~hapose.cli.common.renamed_option`).

    Raises:
        ConfigError: both were given.
    """
    return renamed_option(given, deprecated, old="--format", new="--drive-format", what="the drive layout")
