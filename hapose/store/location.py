"""Where a store lives: a local path or an fsspec URL, behind zarr's one store interface."""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path
from typing import Any

from hapose.errors import StoreError


def is_url(location: str) -> bool:
    """Whether ``location`` is an fsspec URL (``s3://…``, ``file://…``) rather than a path."""
    return "://" in str(location)


def url_protocol(location: str) -> str:
    """The protocol of a URL (``s3`` of ``s3://bucket/x``)."""
    return str(location).split("://", 1)[0]


def _protocol_error(location: str, exc: Exception) -> StoreError:
    """One line for a URL whose protocol fsspec does not know, or whose package is not installed."""
    import fsspec

    protocol = url_protocol(location)
    if isinstance(exc, ImportError):
        return StoreError(
            f"{location}: the '{protocol}' protocol needs a package that is not installed ({exc}); install it "
            "into hapose's environment"
        )
    known = ", ".join(sorted(fsspec.available_protocols()))
    return StoreError(f"{location}: unknown storage protocol '{protocol}'; fsspec knows: {known}")


def open_zarr_store(location: str | Path, *, read_only: bool = False, storage_options: dict[str, Any] | None = None):
    """A zarr store for a local directory or an fsspec URL.

    Args:
        location: a directory path or a URL understood by fsspec.
        read_only: open without write access.
        storage_options: passed to fsspec for URLs (credentials, endpoints).

    Raises:
        StoreError: a URL of a protocol fsspec does not know or cannot load.
    """
    from zarr.storage import FsspecStore, LocalStore

    path = local_path(location)
    if path is not None:
        # file:// URLs too: zarr's LocalStore writes atomically (temp file + rename).
        return LocalStore(path, read_only=read_only)
    return _by_protocol(
        location, lambda: FsspecStore.from_url(str(location), storage_options=storage_options, read_only=read_only)
    )


def url_filesystem(location: str, storage_options: dict[str, Any] | None = None):
    """``(fs, path)``: the fsspec filesystem of a URL and the store's path in it.

    Raises:
        StoreError: an unknown protocol or one whose package is not installed.
    """
    import fsspec

    return _by_protocol(location, lambda: fsspec.core.url_to_fs(str(location), **(storage_options or {})))


def _by_protocol(location: str, open_url):
    """``open_url()``, with fsspec's errors for an unknown protocol, or one whose package is not
    installed, as one :class:`StoreError` line (:func:`_protocol_error`)."""
    try:
        return open_url()
    except ImportError as exc:
        raise _protocol_error(str(location), exc) from None
    except ValueError as exc:
        if "Protocol not known" not in str(exc):
            raise
        raise _protocol_error(str(location), exc) from None


def local_path(location: str | Path) -> Path | None:
    """The directory of a local store (``file://`` URLs included), else ``None``."""
    location = str(location)
    if location.startswith("file://"):
        return Path(location[len("file://") :])
    if is_url(location):
        return None
    return Path(location).expanduser()


def os_error_line(path: Path | str, exc: OSError, doing: str) -> str:
    """What an ``OSError`` on a store path really means, as the start of an error line."""
    if exc.errno == errno.ENOTDIR:
        parent = next((p for p in Path(path).parents if p.exists()), None)
        if parent is not None and not parent.is_dir():
            return f"{path} cannot be a store ({parent} is a file, not a folder)"
    reason = {
        errno.EACCES: "permission denied",
        errno.EPERM: "operation not permitted",
        errno.EROFS: "the file system is read-only",
        errno.ENOTDIR: "a parent of it is a file, not a folder",
        errno.ENOSPC: "no space left on the device",
        errno.ENOENT: "a parent folder does not exist and cannot be created there",
    }.get(exc.errno, exc.strerror or type(exc).__name__)
    return f"{path} cannot be {doing} ({reason})"


#: Kernel file systems that look like folders but store nothing.
VIRTUAL_ROOTS = ("/proc", "/sys")


def check_not_virtual(path: Path) -> None:
    """Refuse a store path under /proc or /sys (they exist, but cannot hold files).

    Raises:
        StoreError: naming the virtual file system.
    """
    resolved = str(path.resolve())
    for root in VIRTUAL_ROOTS:
        if resolved == root or resolved.startswith(root + "/"):
            raise StoreError(
                f"{path} is under {root}, a virtual file system of the kernel that cannot hold a store; "
                "choose a folder on a disk"
            )


def list_location(location: str, storage_options: dict[str, Any] | None = None) -> list[str] | None:
    """The names directly inside a store's folder (or URL prefix); ``None`` when nothing is there.

    Raises:
        StoreError: the location is a file, cannot be read (permissions), or is an unknown URL.
    """
    path = local_path(location)
    if path is None:
        fs, root = url_filesystem(location, storage_options)
        if not fs.exists(root):
            return None
        if fs.isfile(root):
            raise StoreError(f"{location} is a file; a store is a folder (choose another location)")
        return sorted(Path(p.rstrip("/")).name for p in fs.ls(root, detail=False) if p.rstrip("/") != root.rstrip("/"))
    check_not_virtual(path)
    try:
        st = path.stat()
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise StoreError(f"{os_error_line(path, exc, 'read')}; choose another location") from None
    if not stat.S_ISDIR(st.st_mode):
        raise StoreError(f"{path} is a file; a store is a folder (choose another location)")
    try:
        return sorted(os.listdir(path))
    except OSError as exc:
        raise StoreError(f"{os_error_line(path, exc, 'read')}; choose another location") from None


def make_folder(location: str, storage_options: dict[str, Any] | None = None) -> None:
    """Create a store's folder (and its parents) where it does not exist yet.

    Raises:
        StoreError: it cannot be created there (read-only file system, permissions, a parent that
            is a file, a path under /proc).
    """
    path = local_path(location)
    if path is None:
        fs, root = url_filesystem(location, storage_options)
        fs.makedirs(root, exist_ok=True)
        return
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StoreError(f"{os_error_line(path, exc, 'created')}; choose a writable location") from None
    if not os.access(path, os.W_OK):
        raise StoreError(f"{path} cannot be written (permission denied); choose a writable location")
