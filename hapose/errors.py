"""The errors hapose raises on bad input.

Each subclasses :class:`HaposeError` and the builtin it refines, so callers can catch either.
The CLI turns a ``HaposeError`` into one line on stderr and exit code 2; messages name the path,
the rule that was broken and what to do.
"""

from __future__ import annotations


class HaposeError(Exception):
    """Base of every error hapose raises on purpose."""


class DatasetNotFoundError(HaposeError, FileNotFoundError):
    """A dataset root, sequence or required file does not exist."""


class InvalidDatasetError(HaposeError, ValueError):
    """A dataset file exists but breaks its format rule (bad calib, short times.txt, ...)."""


class CorruptScanError(InvalidDatasetError):
    """A LiDAR scan file cannot be a valid scan (size, point count)."""


class ConfigError(HaposeError, ValueError):
    """A configuration file or option is invalid."""


class StoreError(HaposeError, ValueError):
    """A store is unreadable, incomplete, or does not match what is asked of it."""


class StoreNotFoundError(StoreError, FileNotFoundError):
    """No hapose store exists at the given location."""


class StoreMismatchError(StoreError):
    """The store was written with another config or other sources; refuse to mix."""


class IntegrityError(StoreError):
    """Stored data do not match their recorded checksums."""


class CheckpointNotFoundError(HaposeError, FileNotFoundError):
    """No checkpoint file exists at the given path."""


class CheckpointError(HaposeError, ValueError):
    """A file is not a hapose checkpoint, or holds a config this hapose cannot build."""


class OutputError(HaposeError, OSError):
    """An output folder or file cannot be written where it is asked (a file where a folder goes)."""


class DamagedScanError(IntegrityError):
    """A stored scan cannot be read back as it was written: its chunk file is missing, cannot be
    decoded or does not match the scan's checksum.

    Attributes:
        sequence: the sequence's name; index: the scan's index in it; frame: its frame id;
        chunk: the key of the chunk file (shard) involved, relative to the store.
    """

    def __init__(self, message: str, *, sequence: str = "", index: int = -1, frame: int = -1, chunk: str = ""):
        super().__init__(message)
        self.sequence, self.index, self.frame, self.chunk = sequence, index, frame, chunk


class StoreLockedError(StoreError):
    """Another process holds a store's write lock."""


class MissingDependencyError(HaposeError, ImportError):
    """An optional package that a chosen option needs is not installed (its extra names it)."""
