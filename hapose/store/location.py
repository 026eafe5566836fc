"""Where a store lives: a local path or an fsspec URL, behind zarr's one store interface."""

from __future__ import annotations

import difflib
import errno
import inspect
import os
import re
import stat
from pathlib import Path
from typing import Any

from hapose.errors import ConfigError, StoreError
from hapose.store.advice import CREATE_BUCKET, HTTP_IS_READ_ONLY, ZIP_IS_READ_ONLY, ZIP_ORIGIN, remote_advice
from hapose.store.transport import error_phrase

#: Protocols a store can be read from but never written to: HTTP has no writes (nor listings).
READ_ONLY_PROTOCOLS = ("http", "https")

#: Options every fsspec filesystem takes (its instance cache and its listings cache), beside its own.
_FSSPEC_OPTIONS = ("skip_instance_cache", "use_listings_cache", "listings_expiry_time", "max_paths")

#: Keys whose values stay strings even when they look like numbers or booleans (credentials).
_STRING_OPTIONS = re.compile(r"(^|_)(key|secret|token|password|username|profile|id)$")


def is_url(location: str | Path) -> bool:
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


def is_read_only_url(location: str | Path) -> bool:
    """Whether ``location`` is a URL of a protocol hapose only reads (``http://``, ``https://``)."""
    return is_url(location) and url_protocol(str(location)).lower() in READ_ONLY_PROTOCOLS


def parse_storage_options(items: list[str] | tuple[str, ...]) -> dict[str, Any]:
    """``--storage-option KEY=VALUE`` arguments as fsspec's keyword arguments.

    A dotted key nests (``client_kwargs.region_name=eu-west-1`` ->
    ``{"client_kwargs": {"region_name": "eu-west-1"}}``). A value ``true``/``false`` is a bool,
    ``none``/``null`` is None, an integer or a decimal number is a number, anything else a
    string; quotes keep a value a string (``key="0123"``), and so do credentials (keys ending in
    ``key``, ``secret``, ``token``, ``password``, ``username``, ``profile``, ``id``) and HTTP
    headers (``headers.*``).

    Raises:
        ConfigError: an item without ``=`` or with an empty key, a key given twice, or a key given
            both a value and nested keys.
    """
    options: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        parts = key.split(".")
        if not sep or not all(parts):
            raise ConfigError(
                f"--storage-option {item!r}: expected KEY=VALUE (e.g. endpoint_url=http://127.0.0.1:9000, "
                "anon=true, client_kwargs.region_name=eu-west-1)"
            )
        node = options
        for depth, part in enumerate(parts[:-1]):
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"--storage-option {item!r}: {'.'.join(parts[: depth + 1])} already has a value")
        if parts[-1] in node:
            raise ConfigError(f"--storage-option {item!r}: {key} is given twice; give it once")
        node[parts[-1]] = _option_value(parts, raw.strip())
    return options


def _option_value(parts: list[str], raw: str) -> Any:
    if len(raw) >= 2 and raw[0] == raw[-1] and raw[0] in "'\"":
        return raw[1:-1]
    if _STRING_OPTIONS.search(parts[-1]) or "headers" in parts[:-1]:  # HTTP headers are strings
        return raw
    lowered = raw.lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    if lowered in ("none", "null"):
        return None
    if re.fullmatch(r"[-+]?\d+", raw):
        return int(raw)
    if re.fullmatch(r"[-+]?(\d+\.\d*|\.\d+|\d+)([eE][-+]?\d+)?", raw):
        return float(raw)
    return raw


def check_storage_options(location: str | Path, storage_options: dict[str, Any] | None) -> None:
    """Refuse options a store's filesystem would not use (fsspec ignores unknown ones silently).

    The top-level keys must be arguments of the protocol's filesystem class (``s3fs.S3FileSystem``
    for ``s3://``) or fsspec's own; for ``http(s)://`` also aiohttp's request options (``headers``,
    ``auth``, ...). Nested keys (``client_kwargs.*``) go unchecked to the library that takes them.

    Raises:
        ConfigError: options for a local store, or a key the filesystem does not take (naming the
            closest one).
        StoreError: the protocol is unknown or its package is not installed.
    """
    if not storage_options:
        return
    if local_path(location) is not None or zip_path(location) is not None:
        raise ConfigError(
            f"{location} is a local store; --storage-option applies only to URL stores (s3://, http(s)://)"
        )
    import fsspec

    protocol = url_protocol(str(location))
    cls = _by_protocol(str(location), lambda: fsspec.get_filesystem_class(protocol))
    known = set(_FSSPEC_OPTIONS)
    for klass in inspect.getmro(cls):
        init = klass.__dict__.get("__init__")
        if init is None:
            continue
        known |= {name for name, p in inspect.signature(init).parameters.items()
                  if name != "self" and p.kind not in (p.VAR_KEYWORD, p.VAR_POSITIONAL)}
    if protocol.lower() in READ_ONLY_PROTOCOLS:
        known |= _aiohttp_request_options()
    for key in storage_options:
        if key not in known:
            close = difflib.get_close_matches(key, sorted(known), n=1)
            hint = f"did you mean {close[0]}? " if close else ""
            raise ConfigError(
                f"--storage-option {key}: {protocol}:// stores ({cls.__module__.split('.')[0]}.{cls.__name__}) take "
                f"no option {key!r}; {hint}it takes: {', '.join(sorted(known - {'asynchronous', 'loop'}))}"
            )


def _aiohttp_request_options() -> set[str]:
    """What fsspec's HTTP filesystem passes to each aiohttp request (``headers``, ``auth``, ``ssl``...)."""
    try:
        import aiohttp

        params = inspect.signature(aiohttp.ClientSession._request).parameters
    except (ImportError, AttributeError, TypeError, ValueError):  # another aiohttp: take what is given
        return set()
    return {n for n, p in params.items() if n not in ("self", "method", "str_or_url") and p.kind != p.VAR_KEYWORD}


def open_zarr_store(location: str | Path, *, read_only: bool = False, storage_options: dict[str, Any] | None = None):
    """A zarr store for a local directory or an fsspec URL.

    Args:
        location: a directory path or a URL understood by fsspec; ``http(s)://`` only to read.
        read_only: open without write access.
        storage_options: passed to fsspec for URLs (credentials, endpoints,
            :func:`check_storage_options`).

    Raises:
        StoreError: a URL of a protocol fsspec does not know or cannot load, or an HTTP URL to write.
        ConfigError: storage options the filesystem does not take.
    """
    from zarr.storage import LocalStore

    z = zip_path(location)
    if z is not None:
        return _zip_store(z, read_only)
    path = local_path(location)
    check_storage_options(location, storage_options)
    if path is not None:
        # file:// URLs too: zarr's LocalStore writes atomically (temp file + rename).
        return LocalStore(path, read_only=read_only)
    if is_read_only_url(location) and not read_only:
        raise read_only_error(str(location))
    options = dict(storage_options or {})
    if url_protocol(str(location)) in ("s3", "s3a"):
        # s3fs asks for a file's size (a HEAD) before each whole-file read, to split a large one into
        # parallel ranges; a store's whole-file reads are small (metadata, per-scan arrays)
        options.setdefault("max_concurrency", 1)

    def open_url():
        from hapose.store.remote import open_url_store

        return open_url_store(str(location), options, read_only=read_only)

    return _by_protocol(location, open_url)


def _zip_store(path: Path, read_only: bool):
    from zarr.storage import ZipStore

    from hapose.errors import StoreNotFoundError

    if not read_only:
        raise StoreError(f"{path}: a zip store can only be read; {ZIP_IS_READ_ONLY}")
    if not path.is_file():
        raise StoreNotFoundError(f"{path} does not exist; {ZIP_ORIGIN}")
    try:
        return ZipStore(path, mode="r")
    except Exception as exc:  # zipfile.BadZipFile and friends
        raise StoreError(f"{path} cannot be opened as a zip file ({type(exc).__name__}: {exc})") from None


def read_only_error(location: str) -> StoreError:
    """The line for writing to an ``http(s)://`` store."""
    return StoreError(f"{location}: an {url_protocol(location)}:// store can only be read; {HTTP_IS_READ_ONLY}")


def url_filesystem(location: str, storage_options: dict[str, Any] | None = None):
    """``(fs, path)``: the fsspec filesystem of a URL and the store's path in it.

    Raises:
        StoreError: an unknown protocol or one whose package is not installed.
        ConfigError: storage options the filesystem does not take.
    """
    import fsspec

    check_storage_options(location, storage_options)
    return _by_protocol(location, lambda: fsspec.core.url_to_fs(str(location), **(storage_options or {})))


def _by_protocol(location: str | Path, open_url):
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


#: Object stores whose first path component is a bucket that must exist before a store goes in it.
BUCKET_PROTOCOLS = ("s3", "s3a", "gs", "gcs")


def remote_call(location: str, doing: str, fn, *args, **kwargs):
    """``fn(*args, **kwargs)`` on a URL store's filesystem, its failures as one :class:`StoreError`
    line (an endpoint that does not answer, credentials refused): for an object store these are
    bad input, not bugs."""
    try:
        return fn(*args, **kwargs)
    except (FileNotFoundError, StoreError):
        raise
    except Exception as exc:
        raise StoreError(f"{location} cannot be {doing} ({error_phrase(exc)}); {remote_advice(location)}") from None


def zip_path(location: str | Path) -> Path | None:
    """The file of a zip store (``x.zip`` or ``zip://x.zip``, as ``hapose publish`` writes it), else ``None``."""
    location = str(location)
    if location.startswith("zip://"):
        return Path(location[len("zip://") :]).expanduser()
    if not is_url(location) and location.endswith(".zip"):
        return Path(location).expanduser()
    return None


def local_path(location: str | Path) -> Path | None:
    """The directory of a local store (``file://`` URLs included), else ``None`` (a URL, or a zip
    file: :func:`zip_path`)."""
    location = str(location)
    if zip_path(location) is not None:
        return None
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
    reasons: dict[int | None, str] = {
        errno.EACCES: "permission denied",
        errno.EPERM: "operation not permitted",
        errno.EROFS: "the file system is read-only",
        errno.ENOTDIR: "a parent of it is a file, not a folder",
        errno.ENOSPC: "no space left on the device",
        errno.ENOENT: "a parent folder does not exist and cannot be created there",
    }
    reason = reasons.get(exc.errno, exc.strerror or type(exc).__name__)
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
        if is_read_only_url(location):
            raise read_only_error(location)  # only writers list a store
        fs, root = url_filesystem(location, storage_options)
        # zarr writes through another instance of the filesystem: this one's listings may be old
        fs.invalidate_cache(root)
        if not remote_call(location, "read", fs.exists, root):
            return None
        if remote_call(location, "read", fs.isfile, root):
            raise StoreError(f"{location} is a file; a store is a folder (choose another location)")
        names = remote_call(location, "read", fs.ls, root, detail=False)
        return sorted(Path(p.rstrip("/")).name for p in names if p.rstrip("/") != root.rstrip("/"))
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
        bucket = root.split("/", 1)[0]
        # s3fs would create a missing bucket, in its default region and with its default policy
        if url_protocol(location) in BUCKET_PROTOCOLS and not remote_call(location, "read", fs.exists, bucket):
            raise StoreError(f"{location}: bucket {bucket} does not exist; {CREATE_BUCKET}")
        remote_call(location, "created", fs.makedirs, root, exist_ok=True)
        return
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StoreError(f"{os_error_line(path, exc, 'created')}; choose a writable location") from None
    if not os.access(path, os.W_OK):
        raise StoreError(f"{path} cannot be written (permission denied); choose a writable location")
