"""Telling a URL store's transport failures (the network, the server, the credentials) from damage.

A scan whose bytes did not arrive must not be reported as damaged, which says: rebuild it.
"""

from __future__ import annotations

#: Packages whose exceptions say a URL store's bytes did not arrive (the network, the server, the
#: credentials), not that the bytes that arrived are damaged.
TRANSPORT_PACKAGES = frozenset({"aiohttp", "aiobotocore", "botocore", "s3fs", "fsspec", "gcsfs", "adlfs", "yarl"})


def is_transport_error(exc: BaseException | None) -> bool:
    """Whether ``exc`` (or what caused it) came from a remote filesystem's transport rather than
    from zarr's codecs: a reading that must not be reported as damage (which says: rebuild)."""
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, ConnectionError | TimeoutError) or type(exc).__module__.split(".")[0] in TRANSPORT_PACKAGES:
            return True
        tb = exc.__traceback__
        while tb is not None and tb.tb_next is not None:
            tb = tb.tb_next
        if tb is not None and str(tb.tb_frame.f_globals.get("__name__", "")).split(".")[0] in TRANSPORT_PACKAGES:
            return True  # aiohttp's RuntimeErrors ("... inside a task"), say
        exc = exc.__cause__ or exc.__context__
    return False


def error_phrase(exc: BaseException) -> str:
    """An exception as a short phrase on one line: its type and its message's first sentence."""
    text = " ".join(str(exc).split()).split(". ")[0].rstrip(".")
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__
