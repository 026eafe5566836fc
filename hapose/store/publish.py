"""``hapose publish``: copy the complete sequences of a finished store to where another team reads
it (a local folder, an ``s3://`` URL or one ``.zip`` file), then verify the copy.

The copy holds the source's root metadata with only the complete sequences listed, and every key of
those sequences, byte for byte. The root ``zarr.json`` is written last, so a reader never sees a
half-copied store as one. A local folder or a zip file is written under a temporary name beside
the destination and renamed once verified; nothing at the destination is replaced (it must not
exist, or be an empty folder or prefix). The copy is verified with
:meth:`~hapose.store.PoseStore.verify` (every scan against its checksum, every sequence against its
content fingerprint), and its fingerprints must equal the source's.
"""

from __future__ import annotations

import json
import logging
import os
import secrets
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

from hapose.errors import OutputError, StoreError
from hapose.store.advice import FINISH_STORE, PUBLISH_AGAIN
from hapose.store.location import is_url, list_location, open_zarr_store, zip_path
from hapose.store.nodes import sync

logger = logging.getLogger(__name__)

#: What a store holds that is not copied: the writer's lock and zarr's temporary files.
_SKIPPED = (".hapose-lock",)


@dataclass
class PublishReport:
    """What :func:`publish_store` copied and checked."""

    source: str
    destination: str
    sequences: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    keys: int = 0
    bytes: int = 0
    scans_verified: int = 0
    seconds: float = 0.0


def _keys(store, prefix: str) -> list[str]:
    async def collect():
        return [k async for k in store.list_prefix(prefix)]

    return sorted(sync(collect()))


def _get(store, key: str) -> bytes:
    from zarr.core.buffer import default_buffer_prototype

    buf = sync(store.get(key, prototype=default_buffer_prototype()))
    if buf is None:
        raise StoreError(f"{key} vanished from the source store while it was copied; {PUBLISH_AGAIN}")
    return buf.to_bytes()


def _set(store, key: str, data: bytes) -> None:
    from zarr.core.buffer import cpu

    sync(store.set(key, cpu.Buffer.from_bytes(data)))


def root_metadata(raw: bytes, keep: list[str]) -> bytes:
    """The root ``zarr.json`` of a copy that holds only sequences ``keep``: the other sequences are
    dropped from the ``sequences`` attribute and from the consolidated metadata, if any."""
    meta = json.loads(raw)
    attrs = meta.get("attributes", {})
    attrs["sequences"] = {k: v for k, v in attrs.get("sequences", {}).items() if k in keep}
    consolidated = meta.get("consolidated_metadata")
    if isinstance(consolidated, dict) and isinstance(consolidated.get("metadata"), dict):
        consolidated["metadata"] = {
            k: v for k, v in consolidated["metadata"].items() if k.split("/", 1)[0] in keep
        }
    return json.dumps(meta, indent=2).encode()


def _check_destination(destination: str, storage_options: dict | None) -> None:
    """A destination must be new: a missing path, an empty folder or an empty prefix."""
    z = zip_path(destination)
    if z is not None:
        if z.exists():
            raise OutputError(f"{z} exists; publish writes a new zip file: choose another name")
        if not z.parent.is_dir():
            raise OutputError(f"{z.parent} is not a folder; the zip file goes into an existing folder")
        return
    if is_url(destination):
        held = list_location(destination, storage_options)
        if held:
            raise OutputError(
                f"{destination} already holds {', '.join(sorted(held)[:5])}{' ...' if len(held) > 5 else ''}; "
                "publish writes a new store: choose an empty prefix"
            )
        return
    p = Path(destination)
    if p.exists() and (not p.is_dir() or any(p.iterdir())):
        what = "is a file" if not p.is_dir() else "is not empty"
        raise OutputError(f"{p} {what}; publish writes a new store: choose a new or empty folder")
    if not p.parent.is_dir():
        raise OutputError(f"{p.parent} is not a folder; the store goes into an existing folder")


def publish_store(
    source: str | Path,
    destination: str | Path,
    *,
    storage_options: dict | None = None,
    progress=None,
) -> PublishReport:
    """Copy the complete sequences of store ``source`` to ``destination`` and verify the copy.

    Args:
        source: a store (path or URL, ``.zip`` included).
        destination: a new local folder, an ``s3://`` (or other writable fsspec) URL of an empty
            prefix, or a ``.zip`` path (``zip://`` too).
        storage_options: fsspec options for whichever side is a URL.
        progress: ``progress(n)`` after each key copied and each scan verified.

    Returns:
        What was copied and verified.

    Raises:
        StoreError: the source is not a readable hapose store (a newer schema: one line naming
            both versions), holds no complete sequence, or the copy does not verify.
        OutputError: the destination exists (non-empty) or cannot be written.
    """
    from hapose.store.reader import PoseStore

    t0 = time.perf_counter()
    source, destination = str(source), str(destination)
    remote = lambda loc: is_url(loc) and zip_path(loc) is None  # noqa: E731
    src_options = storage_options if remote(source) else None
    dst_options = storage_options if remote(destination) else None
    src = PoseStore(source, storage_options=src_options)
    complete = src.complete_sequences
    if not complete:
        raise StoreError(f"{source} holds no complete sequence; {FINISH_STORE}")
    report = PublishReport(source=source, destination=destination, sequences=complete,
                           skipped=[n for n in src.sequence_names if n not in complete])
    _check_destination(destination, dst_options)
    src_store = open_zarr_store(source, read_only=True, storage_options=src_options)

    z = zip_path(destination)
    local = None if is_url(destination) or z is not None else Path(destination)
    # a zip file or a local folder is written under a temporary name beside it, then renamed
    final = z if z is not None else local
    staged = None if final is None else final.parent / f".{final.name}.{secrets.token_hex(4)}.partial"
    target = destination if staged is None else str(staged)
    try:
        if z is not None:
            from zarr.storage import ZipStore

            dst = ZipStore(target, mode="w")
        else:
            dst = open_zarr_store(target, storage_options=dst_options)
        try:
            for name in complete:
                for key in _keys(src_store, f"{name}/"):
                    if key.rsplit("/", 1)[-1] in _SKIPPED:
                        continue
                    data = _get(src_store, key)
                    _set(dst, key, data)
                    report.keys += 1
                    report.bytes += len(data)
                    if progress is not None:
                        progress(1)
            root = root_metadata(_get(src_store, "zarr.json"), complete)
            _set(dst, "zarr.json", root)  # last: until now the copy is no store
            report.keys += 1
            report.bytes += len(root)
        finally:
            if z is not None:
                dst.close()
        report.scans_verified = _verify(src, target if z is None else f"zip://{staged}", dst_options, progress)
        if staged is not None and final is not None:
            if local is not None and local.is_dir():
                local.rmdir()  # the empty folder the user gave
            os.replace(staged, final)
    except BaseException:
        if staged is not None and staged.exists():
            # hapose's own temporary copy
            shutil.rmtree(staged) if staged.is_dir() else staged.unlink()
        raise
    report.seconds = time.perf_counter() - t0
    return report


def _verify(src, copy_location: str, storage_options: dict | None, progress) -> int:
    from hapose.store.reader import PoseStore

    copy = PoseStore(copy_location, storage_options=storage_options)
    checked = copy.verify(progress=progress)
    for name in src.complete_sequences:
        a = src.attrs["sequences"][name].get("content_fingerprint")
        b = copy.attrs["sequences"].get(name, {}).get("content_fingerprint")
        if a != b:
            raise StoreError(
                f"the copy of sequence {name} at {copy_location} has fingerprint {b}, the source {a}; {PUBLISH_AGAIN}"
            )
    if copy.fingerprint != src.fingerprint:
        raise StoreError(f"the copy at {copy_location} does not match {src.location}; {PUBLISH_AGAIN}")
    logger.info("verified %d scans of %s", sum(checked.values()), copy_location)
    return sum(checked.values())
