"""Writing the store: create or reopen it, plan the work left, write shards, mark completion.

Concurrency rule: zarr v3 rewrites a whole shard on every write into it, so two writers touching
one shard silently lose each other's chunks. Here exactly one task writes each shard, covering it
whole, and the small per-scan arrays are chunked on the same boundaries. Only the driver writes
metadata and attributes. Each shard task sets its ``shard_done`` flag last, so an interrupted run
resumes from the shards that were not finished, and a task run again (its dask worker lost) writes
nothing into a shard already flagged done.
"""

from __future__ import annotations

import json
import logging
import re
import weakref
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import hapose
from hapose.config import config_fingerprint, first_difference
from hapose.errors import StoreError, StoreMismatchError
from hapose.preprocess.config import PreprocessConfig
from hapose.preprocess.scan import ScanResult
from hapose.preprocess.steps import CHANNELS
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
from hapose.store.schema import (
    FORMAT_NAME,
    META_ARRAYS,
    READ_SCHEMAS,
    SCHEMA_VERSION,
    checksums_fingerprint,
    content_fingerprint,
    keeps_ground,
    num_shards,
    scan_checksum,
    scan_digest,
    shard_bounds,
)

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class SequenceMeta:
    """What the store records of a source sequence before any scan is processed.

    Attributes:
        name: sequence name (``"00"``).
        frame_ids: ``(F,)`` int64 source frame numbers.
        timestamps: ``(F,)`` float64 seconds.
        T_cam0_velo: ``(4, 4)`` LiDAR -> camera 0.
        poses_velo: ``(F, 4, 4)`` GT ``T_velo0_veloi`` or ``None``.
        source_fingerprint: identity of the source files.
        missing: 0-based indices of scans skipped as bad.
        missing_reasons: index -> why, for the ``missing`` scans (one line naming the file).
        source: where the sequence comes from (``"kitti-odometry"``, ``"point-cloud-folder"``,
            ``"rosbag"``).
        assumed: what was assumed for lack of a source file (``T_cam0_velo``, ``timestamps``) -> how.
        kitti_vertical_angle: whether KITTI's vertical-angle fix was applied to its scans (the
            config's, for KITTI's own data only).
    """

    name: str
    frame_ids: np.ndarray
    timestamps: np.ndarray
    T_cam0_velo: np.ndarray
    poses_velo: np.ndarray | None
    source_fingerprint: str
    missing: tuple[int, ...] = field(default_factory=tuple)
    missing_reasons: dict[int, str] = field(default_factory=dict)
    source: str = "kitti-odometry"
    assumed: dict[str, str] = field(default_factory=dict)
    kitti_vertical_angle: bool | None = None

    @property
    def num_scans(self) -> int:
        return len(self.frame_ids)


def _compressors(config: PreprocessConfig):
    from zarr.codecs import BloscCodec, ZstdCodec

    layout = config.store
    if layout.codec == "zstd":
        return [ZstdCodec(level=layout.level)]
    cname = "zstd" if layout.codec == "blosc-zstd" else "lz4"
    return [BloscCodec(cname=cname, clevel=min(layout.level, 9), shuffle="shuffle")]


#: What hapose leaves in a store's folder beside its own files: zarr's temporary writes
#: ("zarr.<uuid4 hex>.partial") and the moved-aside lock of a release.
_LEFTOVER = re.compile(r"(\.[0-9a-f]{32}\.partial|^\.hapose-lock\.[0-9a-f]{32}\.old)$")


def _is_leftover(name: str) -> bool:
    return name == LOCK_NAME or bool(_LEFTOVER.search(name))


def _listing(names: list[str], limit: int = 3) -> str:
    shown = ", ".join(names[:limit])
    return shown + (f" and {len(names) - limit} more" if len(names) > limit else "")


def _sync(coro):
    from zarr.core.sync import sync

    return sync(coro)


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
    replaced for its schema (a warning says so; a new store is schema 2).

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
                 storage_options: dict | None = None, schema_version: int = SCHEMA_VERSION):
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

    def __exit__(self, exc_type, *exc) -> None:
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
        import warnings

        import zarr

        if only_if_missing and (self._node() or {}).get("consolidated_metadata"):
            return
        with warnings.catch_warnings():
            # "not part of the Zarr format 3 specification": zarr-python reads it, and a reader that
            # does not know it reads the metadata files, which are all still there
            warnings.filterwarnings("ignore", message="Consolidated metadata is currently not part")
            # the lock file, and a team's README in the store's folder
            warnings.filterwarnings("ignore", message="Object at .* is not recognized as a component")
            zarr.consolidate_metadata(self._store)

    def _drop_consolidated(self) -> None:
        """Rewrite the root ``zarr.json`` without consolidated metadata before the store's structure
        changes, so that a reader reads the nodes themselves rather than a description of old ones.
        The writer's root was opened without it: any write of its attributes leaves it out."""
        self.root.attrs.update({})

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
        attrs = dict(self.root.attrs)
        meta = attrs.get("hapose", {})
        version = meta.get("schema_version")
        if version not in READ_SCHEMAS:
            raise StoreMismatchError(
                f"{self.location} has store schema {version}, this hapose writes "
                f"schema {SCHEMA_VERSION}; write to a new store or pass --overwrite"
            )
        if attrs.get("config_fingerprint") != self.fingerprint:
            diff = first_difference(attrs.get("preprocess_config", {}), self.config.model_dump(mode="json"))
            raise StoreMismatchError(
                f"{self.location} was written with another preprocessing config ({diff}); "
                "write to a new store or pass --overwrite to replace it"
            )
        # Written on in its own schema: upgrading in place would change the content fingerprints of
        # its complete sequences (and so the store's, which checkpoints record), and replacing it
        # would make 'rebuild it with ... --overwrite' of one damaged sequence delete all the others.
        self.schema_version = version
        if version < SCHEMA_VERSION:
            lacks = ("per-scan digests: its scans are checked with sha256 on read, slower for large "
                     "padding.max_points, and it keeps no ground for --refine icp") if version < 2 else (
                     "the ground points that --refine icp registers")
            logger.warning(
                "%s has store schema %d (an older hapose's, without %s): it is written on in schema %d; "
                "preprocess into a new store for schema %d", self.location, version, lacks, version, SCHEMA_VERSION,
            )
        self._remove_partial_files()

    def _hapose_children(self) -> list[str]:
        """The sequence groups of the store: those its attributes record and those hapose wrote."""
        recorded = set(dict(self.root.attrs).get("sequences", {}))
        names = list_location(self.location, self.storage_options) or []
        return [n for n in names if not _is_leftover(n) and (n in recorded or self._is_sequence_group(n))]

    def _replace(self, store) -> None:
        """Empty a hapose store of another config of its own parts and start it anew."""
        self._remove_partial_files()
        self._drop_consolidated()
        for name in self._hapose_children():
            del self.root[name]
        _sync(store.delete("zarr.json"))
        self._create_root(store)

    def _remove_partial_files(self) -> None:
        # zarr's LocalStore writes through "<key>.<uuid>.partial" files and renames them; a killed
        # writer leaves them behind. They are never read, but they would make two stores of the same
        # content differ on disk. Only the store's root and its sequence groups are searched.
        path = local_path(self.location)
        if path is None:
            return
        leftovers = [p for p in path.glob("*.partial") if _is_leftover(p.name)]
        for name in self._hapose_children():  # everything in a sequence group is hapose's
            leftovers += list((path / name).rglob("*.partial"))
        for leftover in leftovers:
            leftover.unlink(missing_ok=True)

    @property
    def sequences(self) -> dict[str, dict]:
        return dict(self.root.attrs.get("sequences", {}))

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
        if entry is not None and entry.get("source_fingerprint") != meta.source_fingerprint:
            raise StoreMismatchError(
                f"sequence {meta.name} in {self.location} was built from other source files "
                f"(fingerprint {entry.get('source_fingerprint')}, now {meta.source_fingerprint}); "
                "write to a new store or pass --overwrite"
            )
        layout = self.config.store
        n_shards = num_shards(meta.num_scans, layout.scans_per_shard)
        if entry is not None and entry.get("complete"):
            return []
        if entry is not None and meta.name in self.root:
            done = np.asarray(self.root[meta.name]["shard_done"][:])
            return [k for k in range(n_shards) if not done[k]]
        self._create_sequence(meta)
        self._set_entry(
            meta.name,
            {
                "complete": False,
                "num_scans": meta.num_scans,
                "source": meta.source,
                "source_fingerprint": meta.source_fingerprint,
                **({"assumed": dict(meta.assumed)} if meta.assumed else {}),
                **({} if meta.kitti_vertical_angle is None else {"kitti_vertical_angle": meta.kitti_vertical_angle}),
                "has_gt": meta.poses_velo is not None,
                "missing_frames": [int(meta.frame_ids[i]) for i in meta.missing],
                "missing_reasons": {
                    str(int(meta.frame_ids[i])): meta.missing_reasons.get(i, "skipped as broken") for i in meta.missing
                },
            },
        )
        return list(range(n_shards))

    def record_missing(self, name: str, reasons: dict[int, str]) -> None:
        """Record scans (0-based index -> why) found unusable while preprocessing as missing."""
        if not reasons:
            return
        entry = self.sequences[name]
        frame_ids = np.asarray(self.root[name]["frame_ids"][:])
        recorded = dict(entry.get("missing_reasons", {}))
        recorded.update({str(int(frame_ids[i])): reason for i, reason in reasons.items()})
        entry["missing_reasons"] = dict(sorted(recorded.items(), key=lambda kv: int(kv[0])))
        entry["missing_frames"] = sorted({*entry.get("missing_frames", []), *(int(frame_ids[i]) for i in reasons)})
        self._set_entry(name, entry)

    def _create_sequence(self, meta: SequenceMeta) -> None:
        from hapose.geometry import consecutive_relative

        F = meta.num_scans
        P = self.config.padding.max_points
        C = len(CHANNELS)
        S = self.config.store.scans_per_shard
        if (meta.name not in self.sequences and meta.name in (list_location(self.location, self.storage_options) or [])
                and not self._is_sequence_group(meta.name)):
            # Something of the same name that hapose did not write: never replaced.
            raise StoreError(
                f"{self.location}/{meta.name} is not a sequence group hapose wrote; move it out of the store "
                "or write to another store"
            )
        self._drop_consolidated()
        g = self.root.create_group(meta.name, overwrite=True)
        G = self.config.ground.keep_points if keeps_ground(self.schema_version, self.config) else 0
        g.attrs.update(
            {"channels": list(CHANNELS), "num_scans": F, "max_points": P, "scans_per_shard": S,
             **({"max_ground_points": G} if self.schema_version >= 3 else {})}
        )
        comp = _compressors(self.config)
        rows = {"points": P, **({"ground_points": G} if G else {})}
        for array, n in rows.items():
            g.create_array(
                array,
                shape=(F, n, C),
                chunks=(1, n, C),
                shards=(S, n, C),
                dtype="float32",
                compressors=comp,
                fill_value=0.0,
                dimension_names=("scan", "point", "channel"),
            )
            g[array].attrs.update({"channels": list(CHANNELS), "frame": "velo_i"})
        per_scan = {
            "num_points": ("int32", (), 0),
            "scan_ok": ("bool", (), False),
            "ground_plane": ("float32", (4,), np.nan),
            "checksums": ("uint8", (32,), 0),
        }
        if self.schema_version >= 2:
            per_scan["digests"] = ("uint8", (8,), 0)
        if G:
            per_scan["ground_num_points"] = ("int32", (), 0)
            per_scan["ground_digests"] = ("uint8", (8,), 0)
        for name, (dtype, tail, fill) in per_scan.items():
            g.create_array(
                name, shape=(F, *tail), chunks=(S, *tail), dtype=dtype, compressors=comp, fill_value=fill
            )
        g.create_array("shard_done", shape=(num_shards(F, S),), chunks=(1,), dtype="uint8", fill_value=0)

        def put(name: str, data: np.ndarray) -> None:
            g.create_array(name, data=np.ascontiguousarray(data), compressors=comp)

        put("timestamps", meta.timestamps.astype(np.float64))
        put("frame_ids", meta.frame_ids.astype(np.int64))
        put("T_cam0_velo", meta.T_cam0_velo.astype(np.float64))
        if meta.poses_velo is not None:
            put("poses", meta.poses_velo.astype(np.float64))
            put("relative_poses", consecutive_relative(meta.poses_velo))
            g["poses"].attrs.update({"frame": "T_velo0_veloi: scan i in the first scan's LiDAR frame"})
            g["relative_poses"].attrs.update({"frame": "T_veloi_velo(i+1): scan i+1 in scan i's LiDAR frame"})

    def finish_sequence(self, name: str) -> str:
        """Check every shard is written, record the content fingerprint (and in schema 2 the
        checksums' fingerprint) and mark complete."""
        g = self.root[name]
        done = np.asarray(g["shard_done"][:])
        if not done.all():
            raise StoreError(
                f"sequence {name} in {self.location} has unwritten shards {np.flatnonzero(done == 0).tolist()}"
            )
        path = local_path(self.location)
        if path is not None:
            # A dask worker lost mid-shard leaves zarr's partial files behind; another then wrote
            # that shard whole, so they are litter that would make equal stores differ on disk.
            for leftover in (path / name).rglob("*.partial"):
                leftover.unlink(missing_ok=True)
        meta = {k: np.asarray(g[k][:]) for k in (*META_ARRAYS, "ground_digests") if k in g}
        checksums = np.asarray(g["checksums"][:])
        if self.schema_version >= 2:
            fp = content_fingerprint(np.asarray(g["digests"][:]), meta, schema_version=self.schema_version)
            fingerprints = {"content_fingerprint": fp, "checksums_fingerprint": checksums_fingerprint(checksums)}
        else:
            fp = content_fingerprint(checksums, meta, schema_version=self.schema_version)
            fingerprints = {"content_fingerprint": fp}
        entry = self.sequences[name]
        # The missing scans are the ones stored as not ok; a reason a killed run could not record
        # (its shard written, the driver gone) is named as such.
        missing = [int(f) for f in np.asarray(g["frame_ids"][:])[~np.asarray(g["scan_ok"][:], dtype=bool)]]
        reasons = dict(entry.get("missing_reasons", {}))
        for f in missing:
            reasons.setdefault(str(f), "unusable after preprocessing (its reason was lost by an interrupted run)")
        entry.update({
            "complete": True,
            **fingerprints,
            "missing_frames": missing,
            "missing_reasons": {str(f): reasons[str(f)] for f in missing},
        })
        self._set_entry(name, entry)
        self.consolidate()
        return fp


def write_shard(
    location: str,
    name: str,
    shard: int,
    scans_per_shard: int,
    num_scans: int,
    results: list[ScanResult | None],
    storage_options: dict | None = None,
) -> int:
    """Write one whole shard of a sequence, then flag it done. Runs on any dask worker.

    Args:
        location: the store path or URL.
        name: sequence name.
        shard: shard index.
        scans_per_shard: S of the store layout.
        num_scans: F of the sequence.
        results: one result per scan of the shard, ``None`` for a scan skipped as bad.
        storage_options: the filesystem's options for a URL (endpoint, credentials).

    Returns:
        The number of scans written: 0 when the shard is already flagged done, which is left as it
        is. Dask runs a finished task again when its worker is lost while a client still holds its
        result; the shard then written must not be written again, perhaps after the run has ended.
    """
    import zarr

    start, stop = shard_bounds(shard, num_scans, scans_per_shard)
    if len(results) != stop - start:
        raise StoreError(f"shard {shard} of sequence {name} needs {stop - start} scans, got {len(results)}")
    store = open_zarr_store(location, storage_options=storage_options)
    root = zarr.open_group(store, mode="r+", zarr_format=3, use_consolidated=False)
    g = root[name]
    if g["shard_done"][shard]:
        return 0
    # the store's schema, not the array's presence: a schema-2 store missing its digests array fails here
    with_digests = root.attrs["hapose"]["schema_version"] >= 2
    G = int(g.attrs.get("max_ground_points", 0))  # likewise: the sequence's layout, not what is there
    P, C = g["points"].shape[1:]
    points = np.zeros((stop - start, P, C), dtype=np.float32)
    counts = np.zeros(stop - start, dtype=np.int32)
    ok = np.zeros(stop - start, dtype=bool)
    planes = np.full((stop - start, 4), np.nan, dtype=np.float32)
    for j, r in enumerate(results):
        if r is None:
            continue
        points[j] = r.points
        counts[j] = r.num_points
        ok[j] = True
        planes[j] = r.ground_plane
    checksums = np.stack([scan_checksum(points[j], counts[j]) for j in range(stop - start)])
    g["points"][start:stop] = points
    g["num_points"][start:stop] = counts
    g["scan_ok"][start:stop] = ok
    g["ground_plane"][start:stop] = planes
    g["checksums"][start:stop] = checksums
    if with_digests:
        # chunked like checksums, one chunk a shard: written whole by this task alone
        g["digests"][start:stop] = np.stack([scan_digest(points[j], counts[j]) for j in range(stop - start)])
    if G:
        ground = np.zeros((stop - start, G, C), dtype=np.float32)
        ground_counts = np.zeros(stop - start, dtype=np.int32)
        for j, r in enumerate(results):
            if r is not None:
                if r.ground_points is None or r.ground_points.shape != (G, C):
                    raise StoreError(f"shard {shard} of sequence {name}: scan {start + j} has no ground rows "
                                     f"of shape ({G}, {C}) for the store's ground.keep_points")
                ground[j], ground_counts[j] = r.ground_points, r.ground_num_points
        g["ground_points"][start:stop] = ground
        g["ground_num_points"][start:stop] = ground_counts
        g["ground_digests"][start:stop] = np.stack(
            [scan_digest(ground[j], ground_counts[j]) for j in range(stop - start)])
    g["shard_done"][shard] = 1
    return stop - start
