"""zarr stores on fsspec URLs that survive a fork, and an HTTP filesystem for servers without
``Range``. Imported only when a URL store is opened (it imports zarr's and fsspec's filesystems)."""

from __future__ import annotations

import asyncio
import functools
import os
import weakref
from collections import OrderedDict
from typing import Any

import fsspec
from fsspec.implementations.asyn_wrapper import AsyncFileSystemWrapper
from zarr.storage import FsspecStore


class ForkSafeFsspecStore(FsspecStore):
    """zarr's :class:`~zarr.storage.FsspecStore` that opens its filesystem anew in a forked child.

    An async filesystem's connections (aiohttp sessions) belong to the event loop of the process
    that made them; zarr gives a forked child (a DataLoader worker) a new loop, on which the
    parent's connections fail ("attached to a different loop", "Timeout context manager should
    be used inside a task"). Here the first use in another process makes the filesystem again
    with ``make_fs`` (picklable, so the store is too).
    """

    def __init__(self, fs=None, read_only: bool = False, path: str = "/", allowed_exceptions=None, *, make_fs=None):
        self._make_fs = make_fs
        self._fs_pid = os.getpid()
        kwargs = {} if allowed_exceptions is None else {"allowed_exceptions": allowed_exceptions}
        super().__init__(fs if fs is not None else make_fs(), read_only=read_only, path=path, **kwargs)

    @property
    def fs(self):
        if self._fs_pid != os.getpid() and self._make_fs is not None:
            self._fs, self._fs_pid = self._make_fs(), os.getpid()
        return self._fs

    @fs.setter
    def fs(self, value) -> None:
        self._fs = value

    def with_read_only(self, read_only: bool = False) -> ForkSafeFsspecStore:
        return type(self)(self.fs, read_only=read_only, path=self.path, allowed_exceptions=self.allowed_exceptions,
                          make_fs=self._make_fs)


def url_async_filesystem(url: str, options: dict[str, Any]):
    """The async fsspec filesystem of ``url`` (a sync one wrapped), as zarr's ``from_url`` makes it."""
    fs, _ = fsspec.url_to_fs(url, **{"asynchronous": True, **options})
    return fs if fs.async_impl else AsyncFileSystemWrapper(fs, asynchronous=True)


def http_async_filesystem(options: dict[str, Any]):
    """A :class:`RangeTolerantHTTPFileSystem`, async, with ``options``."""
    return _http_class()(asynchronous=True, **options)


def open_url_store(url: str, options: dict[str, Any], *, read_only: bool) -> ForkSafeFsspecStore:
    """The zarr store at ``url`` (``http(s)://`` through :class:`RangeTolerantHTTPFileSystem`)."""
    if fsspec.utils.get_protocol(url) in ("http", "https"):
        return ForkSafeFsspecStore(path=url.rstrip("/"), read_only=read_only,
                                   make_fs=functools.partial(http_async_filesystem, options))
    fs, path = fsspec.url_to_fs(url, **{"asynchronous": True, **options})
    fs = fs if fs.async_impl else AsyncFileSystemWrapper(fs, asynchronous=True)
    return ForkSafeFsspecStore(fs, path=path, read_only=read_only,
                               make_fs=functools.partial(url_async_filesystem, url, options))


@functools.lru_cache(maxsize=1)
def _http_class():
    # aiohttp (fsspec's HTTP) is imported only for an HTTP store
    from fsspec.implementations.http import HTTPFileSystem

    class RangeTolerantHTTPFileSystem(HTTPFileSystem):
        """fsspec's HTTP filesystem, for a server that ignores ``Range`` (Python's ``http.server``).

        RFC 9110 lets a server answer a range request with the whole file (200, not 206), and fsspec
        then hands the whole file back as if it were the range: zarr would decode a shard's bytes
        as its index. Here the asked range is cut out of the whole file, and the last whole files
        are kept (zarr reads a shard's index, then its chunks: one download, not one per read).
        """

        #: bytes of whole files kept for the ranges still to be cut out of them
        whole_file_budget = 64 * 2**20

        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            self._whole: OrderedDict[str, bytes] = OrderedDict()

        async def set_session(self):
            if self._session is None:
                session = await super().set_session()
                # fsspec closes the session of a synchronous instance only: aiohttp would warn
                # "Unclosed client session" as the interpreter exits
                weakref.finalize(self, self.close_session, asyncio.get_running_loop(), session)
            return self._session

        async def _cat_file(self, url, start=None, end=None, **kwargs):
            if start is None and end is None:
                return await super()._cat_file(url, **kwargs)
            if start == end:
                return b""
            if url in self._whole:
                self._whole.move_to_end(url)
                return self._whole[url][slice(start, end)]
            kw = {**self.kwargs, **kwargs}
            headers = {**kw.pop("headers", {}), "Range": await self._process_limits(url, start, end)}
            session = await self.set_session()
            async with session.get(self.encode_url(url), headers=headers, **kw) as r:
                out = await r.read()
                self._raise_not_found_for_status(r, url)
                whole = r.status == 200
            if not whole:
                return out
            if len(out) <= self.whole_file_budget:
                self._whole[url] = out
                while sum(map(len, self._whole.values())) > self.whole_file_budget:
                    self._whole.popitem(last=False)
            return out[slice(start, end)]

    RangeTolerantHTTPFileSystem.__module__ = __name__
    RangeTolerantHTTPFileSystem.__qualname__ = "RangeTolerantHTTPFileSystem"
    return RangeTolerantHTTPFileSystem


def __getattr__(name: str):
    # RangeTolerantHTTPFileSystem by its name (pickling, docs), made on first use
    if name == "RangeTolerantHTTPFileSystem":
        return _http_class()
    raise AttributeError(name)
