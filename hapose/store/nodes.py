"""Typed access to zarr nodes: a group's child as the array or group it must be, attributes as
plain values, and zarr's event loop for the store calls that are only asynchronous."""

from __future__ import annotations

from collections.abc import Coroutine, Mapping
from typing import TYPE_CHECKING, Any, TypeVar

if TYPE_CHECKING:
    import zarr

T = TypeVar("T")


def child_array(group: zarr.Group, name: str) -> zarr.Array:
    """``group[name]``, which must be an array.

    Raises:
        KeyError: there is no node ``name`` (as ``group[name]``).
        TypeError: it is a group.
    """
    import zarr

    node = group[name]
    if not isinstance(node, zarr.Array):
        raise TypeError(f"{group.path}/{name} is a zarr group, not an array")
    return node


def child_group(group: zarr.Group, name: str) -> zarr.Group:
    """``group[name]``, which must be a group.

    Raises:
        KeyError: there is no node ``name`` (as ``group[name]``).
        TypeError: it is an array.
    """
    import zarr

    node = group[name]
    if not isinstance(node, zarr.Group):
        raise TypeError(f"{group.path}/{name} is a zarr array, not a group")
    return node


def node_attrs(node: zarr.Group | zarr.Array) -> Mapping[str, Any]:
    """A node's attributes, whose values are whatever JSON the writer recorded."""
    return node.attrs


def sync(coro: Coroutine[Any, Any, T]) -> T:
    """Run one of a zarr store's coroutines on zarr's own event loop (its filesystem's
    connections belong to that loop)."""
    from zarr.core.sync import sync as zarr_sync

    return zarr_sync(coro)
