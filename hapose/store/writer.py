"""Writing the store: create or reopen it, replace it (``overwrite``) by deleting only its own
parts, plan and record its sequences, mark them complete.

Only the driver writes metadata and attributes; the scans are written by the shard tasks
(:func:`hapose.store.shard.write_shard`). What a run left is planned in
:mod:`hapose.store.resume`, the arrays of a new sequence are laid out in
:mod:`hapose.store.layout`, and the metadata a URL reader opens is consolidated in
:mod:`hapose.store.consolidate`.
"""

from __future__ import annotations

import json
import logging
import re
import weakref
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

import hapose
from hapose.config import config_fingerprint, first_difference
from hapose.errors import StoreError, StoreMismatchError
from hapose.preprocess.config import PreprocessConfig
from hapose.preprocess.steps import CHANNELS
from hapose.store.advice import NEW_STORE_OR_OVERWRITE, NEW_STORE_OR_REPLACE, older_schema_warning
from hapose.store.consolidate import consolidate_metadata, drop_consolidated
from hapose.store.layout import SequenceMeta, create_arrays
from hapose.store.location import (
    check_storage_options,
    is_read_only_url,
    list_location,
    local_path,
    make_folder,
    open_zarr_store,
    os_error_line,
    read_only_error,
    url_filesystem,
)
from hapose.store.lock import LOCK_NAME, StoreLock
from hapose.store.nodes import child_array, child_group, node_attrs, sync
from hapose.store.resume import (
    check_same_source,
    finished_entry,
    pending_shards,
    planned_entry,
    remove_partial_files,
    with_missing,
)
from hapose.store.schema import (
    FORMAT_NAME,
    META_ARRAYS,
    READ_SCHEMAS,
    SCHEMA_VERSION,
    checksums_fingerprint,
    content_fingerprint,
    num_shards,
)

if TYPE_CHECKING:
    import zarr
    from zarr.abc.store import Store

logger = logging.getLogger(__name__)


#: What hapose leaves in a store's folder beside its own files: zarr's temporary writes
#: ("zarr.<uuid4 hex>.partial") and the moved-aside lock of a release.
_LEFTOVER = re.compile(r"(\.[0-9a-f]{32}\.partial|^\.hapose-lock\.[0-9a-f]{32}\.old)$")


def _is_leftover(name: str) -> bool:
    return name == LOCK_NAME or bool(_LEFTOVER.search(name))


def _listing(names: list[str], limit: int = 3) -> str:
    shown = ", ".join(names[:limit])
    return shown + (f" and {len(names) - limit} more" if len(names) > limit else "")


class StoreWriter:
    """Opens (or creates) a store for one preprocessing config and writes sequences into it.

    It writes only into a new or empty folder or into a hapose store, and holds the store's write
    lock (:class:`hapose.store.lock.StoreLock`) from the start until :meth:`close` (or the end of a
    ``with`` block): one writer per store. ``overwrite`` replaces a hapose store of another config
    by deleting only what a hapose store contains (its root ``zarr.json``, its sequence groups and
    zarr's partial files); anything else in the folder is kept.

    Each finished sequence, and the end of a ``with`` block without an error, leaves the store's
    metadata consolidated into its root ``zarr.json`` (what URL readers open it from); any change of
    the store's structure first drops it, so consolidated metadata is never out of date.

    A store is written on in its own schema: a schema-1 store (an older hapose's, without
    ``digests``) is resumed, extended and rebuilt sequence by sequence as schema 1, never mixed or
    replaced for its schema (a warning says so; a new store is written in :data:`SCHEMA_VERSION`).

    Args:
        location: the store's folder or URL.
        config: the preprocessing config.
        overwrite: replace a store of another config (or of a schema this hapose does not write),
            and rebuild the sequences planned again.
        storage_options: the filesystem's options for a URL.
        schema_version: the schema of a new (or replaced) store: :data:`SCHEMA_VERSION`, or 1 as
            an older hapose wrote it (no ``digests``; for tests of reading such stores).

    Raises:
        StoreError: the location is not empty and not a hapose store, cannot be created, or is an
            ``http(s)://`` URL (read-only).
        StoreLockedError: another live process is writing the store.
        StoreMismatchError: a store of another schema or config, without ``overwrite``.
    """

    def __init__(self, location: str | Path, config: PreprocessConfig, *, overwrite: bool = False,
                 storage_options: dict[str, Any] | None = None, schema_version: int = SCHEMA_VERSION) -> None:
        if is_read_only_url(location):
            raise read_only_error(str(location))
        if schema_version not in READ_SCHEMAS:
            raise ValueError(f"schema_version must be one of {READ_SCHEMAS}, not {schema_version!r}")
        check_storage_options(location, storage_options)  # before anything is written
        self.location = str(location)
        self.schema_version = schema_version
        self.config = config
        self.fingerprint = config_fingerprint(config)
        self.overwrite = overwrite
        self.storage_options = storage_options
        self.root: zarr.Group
        self._lock = StoreLock(self.location, storage_options=storage_options)
        if self._classify() == "new":
            make_folder(self.location, storage_options)
        self._lock.acquire()
        # A writer dropped without close() (or an interpreter exiting) still gives its lock back.
        self._release = weakref.finalize(self, self._lock.release)
        try:
            kind = self._classify()  # again, now that no other writer can change it
            store = self._store = open_zarr_store(self.location, storage_options=storage_options)
            if kind == "new":
                self._create_root(store)
                return
            try:
                self._open_existing(store)
            except StoreMismatchError:
                if not overwrite:
                    raise
                # Another config (or schema): the store is replaced, and only its own parts are deleted.
                self._replace(store)
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Release the store's write lock."""
        self._release()

    def __enter__(self) -> StoreWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *exc: object) -> None:
        try:
            if exc_type is None:
                self.consolidate(only_if_missing=True)  # a store of an older hapose gets it too
        finally:
            self.close()

    # --- consolidated metadata --------------------------------------------------------------------

    def consolidate(self, *, only_if_missing: bool = False) -> None:
        """Write every group's and array's metadata into the root ``zarr.json`` (zarr's consolidated
        metadata), from which readers of a URL open the store in one request.

        Args:
            only_if_missing: only where the root has none (a store of an older hapose).
        """
        if only_if_missing and (self._node() or {}).get("consolidated_metadata"):
            return
        consolidate_metadata(self._store)

    # --- what is at the location ------------------------------------------------------------------

    def _read_key(self, key: str) -> bytes | None:
        path = local_path(self.location)
        try:
            if path is not None:
                return (path / key).read_bytes()
            fs, root = url_filesystem(self.location, self.storage_options)
            return fs.cat_file(root.rstrip("/") + "/" + key)
        except (FileNotFoundError, IsADirectoryError, NotADirectoryError):
            return None
        except OSError as exc:
            line = os_error_line(f"{self.location}/{key}", exc, "read")
            raise StoreError(f"{line}; choose another location") from None

    def _node(self, prefix: str = "") -> dict | None:
        """The zarr metadata at ``prefix`` (``""``: the root) as a dict; None when absent or not JSON."""
        raw = self._read_key(f"{prefix}/zarr.json" if prefix else "zarr.json")
        if raw is None:
            return None
        try:
            node = json.loads(raw)
        except ValueError:
            return {}
        return node if isinstance(node, dict) else {}

    def _is_sequence_group(self, name: str) -> bool:
        """Whether ``name`` is a sequence group hapose wrote (its zarr.json carries hapose's attributes)."""
        node = self._node(name)
        attrs = (node or {}).get("attributes") or {}
        return (node or {}).get("node_type") == "group" and {"num_scans", "scans_per_shard", "max_points"} <= set(attrs)

    def _classify(self) -> str:
        """``"new"`` (missing, or empty but for hapose's leftovers) or ``"hapose"`` (a hapose store).

        Raises:
            StoreError: anything else: a file, an unreadable path, a foreign folder or zarr node.
        """
        names = list_location(self.location, self.storage_options)
        if names is None:
            return "new"
        foreign = [n for n in names if not _is_leftover(n)]
        if not foreign:
            return "new"
        if "zarr.json" not in names:
            raise StoreError(
                f"{self.location} is a folder that is not a hapose store (it holds {_listing(foreign)}); "
                "choose a new or empty folder"
            )
        node = self._node() or {}  # a zarr.json that is a folder, say
        if (node.get("attributes") or {}).get("hapose", {}).get("format") == FORMAT_NAME:
            return "hapose"
        if node.get("node_type") in ("group", "array"):
            kind = node["node_type"]
            raise StoreError(f"{self.location} is a zarr {kind} but not a hapose store; choose another path")
        raise StoreError(f"{self.location} holds a zarr.json that is not a hapose store's; choose another path")

    # --- creating, opening, replacing -------------------------------------------------------------

    def _root_attrs(self) -> dict:
        return {
            "hapose": {
                "format": FORMAT_NAME,
                "schema_version": self.schema_version,
                "hapose_version": hapose.__version__,
            },
            "channels": list(CHANNELS),
            "preprocess_config": self.config.model_dump(mode="json"),
            "config_fingerprint": self.fingerprint,
            "sequences": {},
        }

    def _create_root(self, store) -> None:
        import zarr

        # The attributes go with the root's zarr.json: no moment where it exists without them.
        self.root = zarr.create_group(store, attributes=self._root_attrs())

    def _open_existing(self, store) -> None:
        """Open a hapose store of a schema this hapose writes (:data:`READ_SCHEMAS`) and of this
        config; what is written into it is written in its schema.

        Raises:
            StoreError: it cannot be opened; StoreMismatchError: another schema or config.
        """
        import zarr

        try:
            # not from consolidated metadata: the writer sees the nodes as they are, and its writes
            # of the root's attributes leave consolidated metadata out until it is written anew
            self.root = zarr.open_group(store, mode="r+", use_consolidated=False)
        except Exception as exc:  # zarr raises several types for damaged metadata
            raise StoreError(
                f"{self.location} cannot be opened as a hapose store ({exc}); choose another path"
            ) from None
        attrs: dict[str, Any] = dict(self.root.attrs)
        meta = attrs.get("hapose", {})
        version = meta.get("schema_version")
        if version not in READ_SCHEMAS:
            raise StoreMismatchError(
                f"{self.location} has store schema {version}, this hapose writes "
                f"schema {SCHEMA_VERSION}; {NEW_STORE_OR_OVERWRITE}"
            )
        if attrs.get("config_fingerprint") != self.fingerprint:
            diff = first_difference(attrs.get("preprocess_config", {}), self.config.model_dump(mode="json"))
            raise StoreMismatchError(
                f"{self.location} was written with another preprocessing config ({diff}); {NEW_STORE_OR_REPLACE}"
            )
        # Written on in its own schema: upgrading in place would change the content fingerprints of
        # its complete sequences (and so the store's, which checkpoints record), and replacing it
        # would make 'rebuild it with ... --overwrite' of one damaged sequence delete all the others.
        self.schema_version = version
        if version < SCHEMA_VERSION:
            logger.warning("%s", older_schema_warning(self.location, version, SCHEMA_VERSION))
        self._remove_partial_files()

    def _hapose_children(self) -> list[str]:
        """The sequence groups of the store: those its attributes record and those hapose wrote."""
        recorded = set(node_attrs(self.root).get("sequences", {}))
        names = list_location(self.location, self.storage_options) or []
        return [n for n in names if not _is_leftover(n) and (n in recorded or self._is_sequence_group(n))]

    def _replace(self, store: Store) -> None:
        """Empty a hapose store of another config of its own parts and start it anew."""
        self._remove_partial_files()
        drop_consolidated(self.root)
        for name in self._hapose_children():
            del self.root[name]
        sync(store.delete("zarr.json"))
        self._create_root(store)

    def _remove_partial_files(self) -> None:
        """zarr's partial files a killed writer left (:func:`~hapose.store.resume.remove_partial_files`):
        only the store's root and its sequence groups are searched."""
        path = local_path(self.location)
        if path is None:
            return
        leftovers = [p for p in path.glob("*.partial") if _is_leftover(p.name)]
        remove_partial_files(path, leftovers, self._hapose_children())

    @property
    def sequences(self) -> dict[str, dict[str, Any]]:
        """The sequences' records in the root attributes, by name."""
        return dict(node_attrs(self.root).get("sequences", {}))

    def _set_entry(self, name: str, entry: dict) -> None:
        seqs = self.sequences
        seqs[name] = entry
        self.root.attrs.update({"sequences": dict(sorted(seqs.items()))})

    def plan_sequence(self, meta: SequenceMeta) -> list[int]:
        """Prepare a sequence and return the shards still to write (empty when complete).

        Raises:
            StoreMismatchError: the store holds this sequence built from other source files.
        """
        entry = self.sequences.get(meta.name)
        if entry is not None and self.overwrite:
            # Rebuilt from scratch; _create_sequence replaces the group.
            entry = None
        if entry is not None:
            check_same_source(entry, meta, self.location)
        n_shards = num_shards(meta.num_scans, self.config.store.scans_per_shard)
        if entry is not None and entry.get("complete"):
            return []
        if entry is not None and meta.name in self.root:
            done = np.asarray(child_array(child_group(self.root, meta.name), "shard_done")[:])
            return pending_shards(done, n_shards)
        self._create_sequence(meta)
        self._set_entry(meta.name, planned_entry(meta))
        return list(range(n_shards))

    def record_missing(self, name: str, reasons: dict[int, str]) -> None:
        """Record scans (0-based index -> why) found unusable while preprocessing as missing."""
        if not reasons:
            return
        entry = self.sequences[name]
        frame_ids = np.asarray(self._array(name, "frame_ids")[:])
        self._set_entry(name, with_missing(entry, frame_ids, reasons))

    def _array(self, name: str, array: str) -> zarr.Array:
        return child_array(child_group(self.root, name), array)

    def _create_sequence(self, meta: SequenceMeta) -> None:
        if (meta.name not in self.sequences and meta.name in (list_location(self.location, self.storage_options) or [])
                and not self._is_sequence_group(meta.name)):
            # Something of the same name that hapose did not write: never replaced.
            raise StoreError(
                f"{self.location}/{meta.name} is not a sequence group hapose wrote; move it out of the store "
                "or write to another store"
            )
        drop_consolidated(self.root)
        g = self.root.create_group(meta.name, overwrite=True)
        create_arrays(g, meta, self.config, self.schema_version)

    def finish_sequence(self, name: str) -> str:
        """Check every shard is written, record the content fingerprint (and from schema 2 the
        checksums' fingerprint) and mark complete."""
        g = child_group(self.root, name)
        done = np.asarray(child_array(g, "shard_done")[:])
        if not done.all():
            raise StoreError(
                f"sequence {name} in {self.location} has unwritten shards {np.flatnonzero(done == 0).tolist()}"
            )
        path = local_path(self.location)
        if path is not None:
            # A dask worker lost mid-shard leaves zarr's partial files behind; another then wrote
            # that shard whole, so they are litter that would make equal stores differ on disk.
            remove_partial_files(path, [], [name])
        meta = {k: np.asarray(child_array(g, k)[:]) for k in (*META_ARRAYS, "ground_digests") if k in g}
        checksums = np.asarray(child_array(g, "checksums")[:])
        fingerprints: dict[str, str]
        if self.schema_version >= 2:
            fp = content_fingerprint(np.asarray(child_array(g, "digests")[:]), meta, schema_version=self.schema_version)
            fingerprints = {"content_fingerprint": fp, "checksums_fingerprint": checksums_fingerprint(checksums)}
        else:
            fp = content_fingerprint(checksums, meta, schema_version=self.schema_version)
            fingerprints = {"content_fingerprint": fp}
        entry = finished_entry(self.sequences[name], fingerprints, np.asarray(child_array(g, "frame_ids")[:]),
                               np.asarray(child_array(g, "scan_ok")[:]))
        self._set_entry(name, entry)
        self.consolidate()
        return fp
