"""Opening a store for reading: a validated open with one-line errors, its attributes and
sequences, and its listing. The summary (:mod:`hapose.store.summary`) and the integrity check
(:mod:`hapose.store.verify`) are reached from :class:`PoseStore` too."""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hapose.errors import IntegrityError, StoreError, StoreNotFoundError
from hapose.preprocess.config import PreprocessConfig
from hapose.store.advice import CREATE_STORE, FINISH_SEQUENCE, UPGRADE, rebuild_advice, remote_advice
from hapose.store.location import (
    check_storage_options,
    is_read_only_url,
    local_path,
    open_zarr_store,
    os_error_line,
    zip_path,
)
from hapose.store.nodes import child_group, sync
from hapose.store.schema import FORMAT_NAME, GROUND_ARRAYS, READ_SCHEMAS, per_scan_arrays
from hapose.store.sequence import StoredSequence
from hapose.store.summary import store_summary
from hapose.store.transport import error_phrase
from hapose.store.verify import verify_store

logger = logging.getLogger(__name__)


class PoseStore:
    """A hapose store opened for reading: a folder, or a URL (``s3://``, ``http(s)://``, any fsspec
    protocol).

    A URL store is opened from its consolidated metadata (the root ``zarr.json`` holds every
    group's and array's metadata, written when a sequence finishes): one request opens the store
    and every sequence in it, and an HTTP server, which cannot list, serves it. A store without
    consolidated metadata (written by an older hapose, or still being written) is read node by
    node. A local store is read node by node, so a damaged metadata file is noticed.

    Args:
        location: the store's folder or URL.
        storage_options: the filesystem's options for a URL (endpoint, region, credentials,
            ``anon``): :func:`hapose.store.location.check_storage_options`.

    Raises:
        StoreNotFoundError: nothing is at ``location``.
        StoreError: it is not a hapose store, or of another schema version, or cannot be reached.
        ConfigError: storage options the filesystem does not take.
    """

    def __init__(self, location: str | Path, *, storage_options: dict[str, Any] | None = None) -> None:
        import zarr

        self.root: zarr.Group

        self.location = str(location)
        self.storage_options = storage_options
        check_storage_options(self.location, storage_options)
        path = local_path(self.location)
        if path is not None:
            try:
                has_root = (path / "zarr.json").is_file()
            except OSError as exc:  # permissions: not "no such store"
                raise StoreError(
                    f"{os_error_line(path / 'zarr.json', exc, 'read')}; check the store's permissions"
                ) from None
        if path is not None and not has_root:
            if not path.exists():
                raise StoreNotFoundError(f"{path} does not exist; {CREATE_STORE}")
            raise StoreError(f"{path} has no zarr.json; it is not a hapose store")
        store = open_zarr_store(self.location, read_only=True, storage_options=storage_options)
        try:
            if path is None:
                # zarr_format 3: zarr would otherwise also ask for a v2 store's three files, each a request
                self.root = zarr.open_group(store, mode="r", zarr_format=3, use_consolidated=None)
            else:
                self.root = zarr.open_group(store, mode="r", use_consolidated=False)
        except PermissionError as exc:
            if path is None:
                raise StoreError(
                    f"{self.location} cannot be read ({error_phrase(exc)}); {remote_advice(self.location)}"
                ) from None
            raise StoreError(f"{os_error_line(self.location, exc, 'read')}; check the store's permissions") from None
        except FileNotFoundError:
            where = "" if path is not None else f" (no {self.location.rstrip('/')}/zarr.json)"
            raise StoreNotFoundError(
                f"{self.location} does not exist{where}; {CREATE_STORE}"
            ) from None
        except Exception as exc:
            if path is None:
                raise StoreError(
                    f"{self.location} cannot be opened ({error_phrase(exc)}); {remote_advice(self.location)}"
                ) from None
            raise StoreError(f"{self.location} cannot be opened as a zarr group ({exc})") from None
        self.attrs: dict[str, Any] = dict(self.root.attrs)
        meta = self.attrs.get("hapose", {})
        if meta.get("format") != FORMAT_NAME:
            raise StoreError(f"{self.location} is not a hapose store (no 'hapose' format attribute)")
        version = meta.get("schema_version")
        if version not in READ_SCHEMAS:
            import hapose

            schemas = f"{', '.join(map(str, READ_SCHEMAS[:-1]))} and {READ_SCHEMAS[-1]}"
            if isinstance(version, int) and version > max(READ_SCHEMAS):
                raise StoreError(
                    f"{self.location} was written by hapose {meta.get('hapose_version', '?')} with store schema "
                    f"{version}; this hapose {hapose.__version__} reads schemas {schemas}: {UPGRADE}"
                )
            raise StoreError(f"{self.location} has store schema {version}; this hapose reads schemas {schemas}")
        self.schema_version: int = version

    @property
    def fingerprint(self) -> str:
        """Identity of the store's content: its config and the complete sequences' fingerprints."""
        import hashlib

        h = hashlib.sha256(str(self.attrs.get("config_fingerprint")).encode())
        for name, entry in sorted(self.attrs.get("sequences", {}).items()):
            if entry.get("complete"):
                h.update(f"{name}:{entry.get('content_fingerprint')}".encode())
        return "sha256:" + h.hexdigest()

    @property
    def complete_sequences(self) -> list[str]:
        return [n for n, e in sorted(self.attrs.get("sequences", {}).items()) if e.get("complete")]

    @property
    def config(self) -> PreprocessConfig:
        return PreprocessConfig.model_validate(self.attrs["preprocess_config"])

    @property
    def channels(self) -> list[str]:
        return list(self.attrs["channels"])

    @property
    def sequence_names(self) -> list[str]:
        """All sequences recorded, complete or not."""
        return sorted(self.attrs.get("sequences", {}))

    def sequence(self, name: str, *, require_complete: bool = True) -> StoredSequence:
        entries = self.attrs.get("sequences", {})
        if name not in entries:
            raise StoreError(
                f"{self.location} has no sequence {name}; it holds: {', '.join(sorted(entries)) or 'none'}"
            )
        entry = entries[name]
        if require_complete and not entry.get("complete"):
            raise StoreError(
                f"sequence {name} in {self.location} is incomplete (an interrupted preprocess); {FINISH_SEQUENCE}"
            )
        seq = self._open_sequence(name, entry)
        if require_complete:
            self.check_arrays(seq)
        return seq

    def _open_sequence(self, name: str, entry: dict[str, Any]) -> StoredSequence:
        try:
            group = child_group(self.root, name)
        except KeyError:
            raise IntegrityError(
                f"{self.location}: sequence {name} cannot be opened ({name}/zarr.json does not exist); "
                f"the sequence is damaged, {rebuild_advice(self.location, name, self.attrs)}"
            ) from None
        except Exception as exc:
            raise IntegrityError(
                f"{self.location}: sequence {name} cannot be opened ({name}/zarr.json: {error_phrase(exc)}); "
                f"the sequence is damaged, {rebuild_advice(self.location, name, self.attrs)}"
            ) from None
        return StoredSequence(name=name, entry=entry, group=group, location=self.location, store_attrs=self.attrs,
                              schema_version=self.schema_version)

    def check_arrays(self, seq: StoredSequence) -> None:
        """Open every array a sequence must hold (a sequence is complete only if they all open).

        Raises:
            IntegrityError: one line naming the first array that does not open and what to do.
        """
        expected = (*per_scan_arrays(self.schema_version), "shard_done", "timestamps", "frame_ids", "T_cam0_velo")
        if seq.entry.get("has_gt"):
            expected += ("poses", "relative_poses")
        if seq.has_ground:
            expected += GROUND_ARRAYS
        for arr in expected:
            try:
                seq.group[arr]
                continue
            except KeyError:
                cause = f"{seq.name}/{arr}/zarr.json does not exist"
            except Exception as exc:
                cause = f"{seq.name}/{arr}/zarr.json: {error_phrase(exc)}"
            raise IntegrityError(
                f"{self.location}: array {arr} of sequence {seq.name} cannot be opened ({cause}); the sequence is "
                f"damaged, {rebuild_advice(self.location, seq.name, self.attrs)}"
            )

    def key_sizes(self) -> dict[str, int] | None:
        """Bytes of every key (file) of the store, by key relative to the store, from one listing;
        ``None`` for an ``http(s)://`` store, which cannot be listed."""
        path = local_path(self.location)
        if path is not None:
            return {p.relative_to(path).as_posix(): p.stat().st_size for p in path.rglob("*") if p.is_file()}
        if is_read_only_url(self.location):
            return None
        z = zip_path(self.location)
        if z is not None:
            import zipfile

            with zipfile.ZipFile(z) as zf:
                return {i.filename: i.compress_size for i in zf.infolist() if not i.is_dir()}
        from zarr.storage import FsspecStore

        store = self.root.store
        if not isinstance(store, FsspecStore):  # open_zarr_store opens every other URL as one
            raise TypeError(f"{self.location} is opened as a {type(store).__name__}, not an FsspecStore")
        fs, root = store.fs, store.path.rstrip("/")
        try:
            # zarr's own event loop: its filesystem's connections belong to that loop
            found = sync(fs._find(root, detail=True))
        except Exception as exc:  # the network, credentials
            raise StoreError(
                f"{self.location} cannot be listed ({error_phrase(exc)}); {remote_advice(self.location)}"
            ) from None
        prefix = len(root) + 1
        return {k[prefix:]: int(v.get("size") or 0) for k, v in found.items() if v.get("type") != "directory"}

    def size_on_disk(self) -> int | None:
        """Bytes the store occupies (all keys, metadata included); ``None`` where it cannot be listed (HTTP)."""
        sizes = self.key_sizes()
        return None if sizes is None else sum(sizes.values())

    def summary(self) -> dict[str, Any]:
        """Sequences, scan counts, parameters and sizes, as plain data (the sizes ``None`` for a
        store that cannot be listed: HTTP): :func:`hapose.store.summary.store_summary`."""
        return store_summary(self)

    def verify(self, progress: Callable[[int], object] | None = None) -> dict[str, int]:
        """Read every chunk of every sequence and check it against the recorded checksums (sha256)
        and, from schema 2, digests (xxh3_64): :func:`hapose.store.verify.verify_store`.

        Args:
            progress: optional callable ``progress(n)`` called after each scan read.

        Returns:
            Scans checked per sequence.

        Raises:
            IntegrityError: a scan, a metadata array or a shard flag does not match.
        """
        return verify_store(self, progress)
