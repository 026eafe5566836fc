"""hapose's errors (hapose.errors): each is a HaposeError and the builtin it refines, so a caller
may catch either; DamagedScanError says where the damage is."""

from __future__ import annotations

import inspect

import pytest

import hapose.errors as errors
from hapose.errors import (
    CheckpointError,
    CheckpointNotFoundError,
    ConfigError,
    CorruptScanError,
    DamagedScanError,
    DatasetNotFoundError,
    HaposeError,
    IntegrityError,
    InvalidDatasetError,
    MissingDependencyError,
    OutputError,
    StoreError,
    StoreLockedError,
    StoreMismatchError,
    StoreNotFoundError,
)

#: Each error and the builtin it refines.
BUILTIN = {
    DatasetNotFoundError: FileNotFoundError,
    InvalidDatasetError: ValueError,
    CorruptScanError: ValueError,
    ConfigError: ValueError,
    StoreError: ValueError,
    StoreNotFoundError: FileNotFoundError,
    StoreMismatchError: ValueError,
    IntegrityError: ValueError,
    CheckpointNotFoundError: FileNotFoundError,
    CheckpointError: ValueError,
    OutputError: OSError,
    DamagedScanError: ValueError,
    StoreLockedError: ValueError,
    MissingDependencyError: ImportError,
}


def test_every_error_of_the_module_is_listed_here():
    defined = {c for _, c in inspect.getmembers(errors, inspect.isclass) if c.__module__ == errors.__name__}
    assert defined == set(BUILTIN) | {HaposeError}


@pytest.mark.parametrize(("error", "builtin"), BUILTIN.items(), ids=lambda c: getattr(c, "__name__", ""))
def test_each_error_is_a_hapose_error_and_its_builtin(error, builtin):
    assert issubclass(error, HaposeError) and issubclass(error, builtin)
    assert error.__doc__  # says when it is raised
    for catch in (HaposeError, builtin):
        with pytest.raises(catch, match="^the message$"):
            raise error("the message")


def test_the_refinements_keep_their_parents():
    assert issubclass(CorruptScanError, InvalidDatasetError)
    assert issubclass(StoreNotFoundError, StoreError) and issubclass(StoreMismatchError, StoreError)
    assert issubclass(DamagedScanError, IntegrityError) and issubclass(StoreLockedError, StoreError)


def test_a_damaged_scan_says_where_it_is():
    e = DamagedScanError("scan 3 of 00 is damaged", sequence="00", index=3, frame=13, chunk="00/points/c/0")
    assert str(e) == "scan 3 of 00 is damaged"
    assert (e.sequence, e.index, e.frame, e.chunk) == ("00", 3, 13, "00/points/c/0")
    bare = DamagedScanError("damaged")
    assert (bare.sequence, bare.index, bare.frame, bare.chunk) == ("", -1, -1, "")
