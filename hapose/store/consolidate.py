"""Consolidated metadata: every group's and array's metadata in the root ``zarr.json``, from which
readers of a URL open a store in one request. It is written when a sequence finishes and dropped
before the store's structure changes, so it is never out of date."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import zarr
    from zarr.abc.store import Store


def consolidate_metadata(store: Store) -> None:
    """Write every group's and array's metadata of ``store`` into its root ``zarr.json`` (zarr's
    consolidated metadata)."""
    import warnings

    import zarr

    with warnings.catch_warnings():
        # "not part of the Zarr format 3 specification": zarr-python reads it, and a reader that
        # does not know it reads the metadata files, which are all still there
        warnings.filterwarnings("ignore", message="Consolidated metadata is currently not part")
        # the lock file, and a team's README in the store's folder
        warnings.filterwarnings("ignore", message="Object at .* is not recognized as a component")
        zarr.consolidate_metadata(store)


def drop_consolidated(root: zarr.Group) -> None:
    """Rewrite the root ``zarr.json`` without consolidated metadata before the store's structure
    changes, so that a reader reads the nodes themselves rather than a description of old ones.
    ``root`` must have been opened without it: any write of its attributes then leaves it out."""
    root.attrs.update({})
