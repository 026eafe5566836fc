"""The drive formats hapose reads, one module a format, each registered here.

A format module defines ``FORMAT``, a :class:`~hapose.datasets.formats.registry.DriveFormat`: its
name (``--drive-format``), what it reads, the options it takes, ``detect(path)`` and
``open(path, ...)`` returning :class:`~hapose.datasets.drive.Drive` sequences. A new format is one
module here and one line below; the CLI's messages and :func:`~hapose.datasets.detect_format`
find it through the registry.
"""

from hapose.datasets.formats import folder, kitti, rosbag
from hapose.datasets.formats.registry import (
    FORMATS,
    DriveFormat,
    by_priority,
    formats_line,
    lookup,
    register,
    registered,
)

# In this order in messages and help texts; detect_format tries them by priority.
for _module in (kitti, folder, rosbag):
    register(_module.FORMAT)

__all__ = ["FORMATS", "DriveFormat", "by_priority", "formats_line", "lookup", "register", "registered"]
