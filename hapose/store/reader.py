"""Reading the store: validated open, per-sequence access, summary and integrity checks."""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hapose.errors import DamagedScanError, HaposeError, IntegrityError, StoreError, StoreNotFoundError
from hapose.preprocess.config import PreprocessConfig
from hapose.store.location import (
    check_storage_options,
    is_read_only_url,
    local_path,
    open_zarr_store,
    os_error_line,
    remote_advice,
    remote_reason,
    zip_path,
)
from hapose.store.schema import (
    FORMAT_NAME,
    GROUND_ARRAYS,
    META_ARRAYS,
    PER_SCAN_ARRAYS,
    READ_SCHEMAS,
    SCHEMA_VERSION,
    checksums_fingerprint,
    content_fingerprint,
    per_scan_arrays,
    read_hashes,
    scan_checksum,
    scan_digest,
)

#: The per-scan checks, by the array that holds them: what they compute and what they are called.
SCAN_CHECKS = {
    "checksums": (scan_checksum, "sha256 checksum"),
    "digests": (scan_digest, "xxh3_64 digest"),
}

logger = logging.getLogger(__name__)


def _sync(coro):
    from zarr.core.sync import sync

    return sync(coro)


def rebuild_advice(location: str, name: str, attrs: dict) -> str:
    """What to run to rebuild sequence ``name`` of a store: preprocess it again with the store's
    config (named by preset when one matches), ``--overwrite`` replacing only that sequence."""
    from hapose.config import PRESET_DIR, config_fingerprint
    from hapose.preprocess.config import load_preprocess_config

    for preset in sorted(PRESET_DIR.glob("*.yaml")):
        try:
            if config_fingerprint(load_preprocess_config(preset.stem)) == attrs.get("config_fingerprint"):
                return (f"rebuild it with 'hapose preprocess KITTI_ROOT {location} --sequences {name} --overwrite "
                        f"--config {preset.stem}'")
        except HaposeError:
            continue  # a training preset
    return (
        f"rebuild it with 'hapose preprocess KITTI_ROOT {location} --sequences {name} --overwrite --config CONFIG', "
        f"CONFIG holding the store's preprocess_config ('hapose inspect {location} --json' shows it)"
    )


@dataclass
class StoredSequence:
    """One sequence of a store; per-scan data are read lazily from zarr, each scan checked
    against its stored digest, or its checksum in a schema-1 store (:meth:`scan`).

    Attributes:
        name: sequence name.
        entry: its record in the root attributes (completion, fingerprints, missing frames).
        group: the zarr group.
        location: the store's location (for messages).
        store_attrs: the store's root attributes (for messages).
        schema_version: the store's schema: 2 has per-scan ``digests``, 1 only ``checksums``.
    """

    name: str
    entry: dict
    group: object
    location: str = ""
    store_attrs: dict = field(default_factory=dict)
    schema_version: int = SCHEMA_VERSION

    @property
    def scan_checks(self) -> tuple[str, ...]:
        """The per-scan arrays the sequence holds (:data:`SCAN_CHECKS`), all checked by
        :meth:`PoseStore.verify`."""
        return ("checksums", "digests") if self.schema_version >= 2 else ("checksums",)

    @property
    def read_checks(self) -> tuple[str, ...]:
        """What :meth:`scan` checks: the fast digest where the store has one, else the sha256."""
        return (read_hashes(self.schema_version),)

    @property
    def _fingerprinted(self) -> tuple[str, ...]:
        """The arrays its content fingerprint covers: what a read needs."""
        return (read_hashes(self.schema_version), *META_ARRAYS, *(("ground_digests",) if self.has_ground else ()))

    @property
    def has_ground(self) -> bool:
        """Whether the sequence keeps its removed ground points (:meth:`ground`): schema 3, written
        with ``ground.keep_points`` above 0."""
        return self.schema_version >= 3 and int(self.group.attrs.get("max_ground_points", 0)) > 0

    @property
    def num_scans(self) -> int:
        return int(self.entry["num_scans"])

    @property
    def complete(self) -> bool:
        return bool(self.entry.get("complete"))

    @property
    def has_gt(self) -> bool:
        return "poses" in self.group

    @property
    def points(self):
        """The zarr array ``(F, P_max, C)`` float32; index it to read (unchecked: see :meth:`scan`)."""
        return self.group["points"]

    @functools.cached_property
    def _points(self):
        return self.group["points"]

    @functools.cached_property
    def _ground_points(self):
        return self.group["ground_points"]

    def array(self, name: str) -> np.ndarray:
        """A whole small array (``num_points``, ``poses``, ``timestamps``, ...) as numpy; the
        digests (schema 2; the checksums in schema 1) and the metadata arrays are first checked
        against the sequence's content fingerprint, a schema-2 sequence's checksums against their
        own."""
        if name not in self.group:
            raise StoreError(f"sequence {self.name} has no array {name!r}")
        if self.complete and name in self._fingerprinted:
            return self._content[name].copy()
        if self.complete and name == "checksums":
            return self._checksums.copy()
        return self._read_array(name)

    def _read_array(self, name: str) -> np.ndarray:
        arr = self.group[name]
        try:
            return np.asarray(arr[...])
        except Exception as exc:  # zarr's codecs raise several types for damaged bytes
            if _is_transport_error(exc):
                raise StoreError(
                    f"{self.location}: {self.name}/{name} of sequence {self.name} cannot be read ({_reason(exc)}); "
                    f"{remote_advice(self.location)}"
                ) from None
            # Find the chunk file that is damaged, to name it.
            for coords in np.ndindex(*arr.cdata_shape):
                key = arr.metadata.encode_chunk_key(coords)
                try:
                    arr.get_block_selection(coords)
                except Exception as chunk_exc:
                    raise IntegrityError(
                        f"{self.location}: chunk {self.name}/{name}/{key} of sequence {self.name} is damaged "
                        f"({_reason(chunk_exc)}); {self.advice()}"
                    ) from None
            raise IntegrityError(
                f"{self.location}: {self.name}/{name} of sequence {self.name} cannot be read ({_reason(exc)}); "
                f"{self.advice()}"
            ) from None

    def advice(self, check: bool = True) -> str:
        """What to do about damage: check the whole store, rebuild the sequence."""
        rebuild = rebuild_advice(self.location, self.name, self.store_attrs)
        if not check:
            return rebuild
        return f"check the store with 'hapose inspect {self.location} --verify' and {rebuild}"

    @functools.cached_property
    def _content(self) -> dict[str, np.ndarray]:
        """The digests (checksums in schema 1) and metadata arrays, checked against the recorded
        content fingerprint."""
        got = {k: self._read_array(k) for k in self._fingerprinted if k in self.group}
        hashes = read_hashes(self.schema_version)
        recorded = self.entry.get("content_fingerprint")
        if recorded is not None and content_fingerprint(
                got[hashes], got, schema_version=self.schema_version) != recorded:
            changed = ", ".join(k for k in self._fingerprinted if k in got)
            raise IntegrityError(
                f"{self.location}: the content fingerprint does not match sequence {self.name}'s {hashes} and "
                f"metadata arrays ({self._missing_chunk(got) or f'one of {changed} changed'}); {self.advice(False)}"
            )
        return got

    @functools.cached_property
    def _checksums(self) -> np.ndarray:
        """A schema-2 sequence's checksums, checked against their recorded fingerprint (the content
        fingerprint covers the digests, which reads check; only :meth:`PoseStore.verify` needs these)."""
        got = self._read_array("checksums")
        recorded = self.entry.get("checksums_fingerprint")
        if recorded is not None and checksums_fingerprint(got) != recorded:
            raise IntegrityError(
                f"{self.location}: the checksums fingerprint does not match sequence {self.name}'s checksums "
                f"({self._missing_chunk(['checksums']) or 'they changed'}); {self.advice(False)}"
            )
        return got

    def _missing_chunk(self, arrays) -> str | None:
        """``chunk file KEY does not exist`` for the first missing chunk file of ``arrays``, which
        zarr reads as fill values, or ``None``."""
        for k in arrays:
            for key in self._chunk_keys(k) if k in self.group else ():
                if not self._exists(f"{self.name}/{k}/{key}"):
                    return f"chunk file {self.name}/{k}/{key} does not exist"
        return None

    def _stored(self, name: str) -> np.ndarray:
        """The per-scan hashes ``name`` (:data:`SCAN_CHECKS`), checked against their fingerprint."""
        return self._content[name] if name in self._fingerprinted else self._checksums

    def _chunk_keys(self, name: str) -> list[str]:
        arr = self.group[name]
        return [arr.metadata.encode_chunk_key(c) for c in np.ndindex(*arr.cdata_shape)]

    def _exists(self, key: str) -> bool:
        return bool(_sync(self.group.store.exists(key)))

    @property
    def num_points(self) -> np.ndarray:
        return self.array("num_points")

    @property
    def poses_velo(self) -> np.ndarray:
        """GT ``(F, 4, 4)`` ``T_velo0_veloi`` (the store's ``poses`` array), as
        :attr:`hapose.datasets.KittiSequence.poses_velo`."""
        return self.array("poses")

    @property
    def T_cam0_velo(self) -> np.ndarray:
        return self.array("T_cam0_velo")

    @functools.cached_property
    def _counts(self) -> np.ndarray:
        return self.num_points

    def _frame(self, index: int) -> int:
        try:
            return int(self.array("frame_ids")[index])
        except HaposeError:
            return index

    def _chunk_key(self, array: str, index: int) -> str:
        """The key (relative to the store) of the chunk file of ``array`` holding scan ``index``:
        the shard for ``points``."""
        arr = self._points if array == "points" else self.group[array]
        S = int(self.group.attrs["scans_per_shard"])
        return f"{self.name}/{array}/{arr.metadata.encode_chunk_key((index // S,) + (0,) * (arr.ndim - 1))}"

    def _damaged(self, index: int, what: str, detail: str = "", check: bool = True,
                 cause: str | None = None, checks: tuple[str, ...] = (), *, ground: bool = False) -> DamagedScanError:
        """The error of a scan (``ground``: its kept ground) that does not read back: names the
        store, the sequence, the frame, the chunk file, and what to do (``checks``: the per-scan
        arrays it was compared with)."""
        rows, count = ("ground_points", "ground_num_points") if ground else ("points", "num_points")
        shard = self._chunk_key(rows, index)
        cause = cause or f"chunk {shard} is damaged{detail}"
        if what.startswith("does not match"):
            # Zarr reads a missing chunk file as zeros: tell a deleted file from changed bytes.
            hashes = [self._chunk_key(k, index) for k in checks]
            for key in (shard, self._chunk_key(count, index), *hashes):
                if not self._exists(key):
                    what, cause = "is missing", f"chunk file {key} does not exist"
                    break
        frame = self._frame(index)
        subject = f"the ground of scan {index}" if ground else f"scan {index}"
        return DamagedScanError(
            f"{self.location}: {subject} (frame {frame}) of sequence {self.name} {what} ({cause}); "
            f"{self.advice(check)}",
            sequence=self.name, index=index, frame=frame, chunk=shard,
        )

    def check_scan(self, index: int, row: np.ndarray, *, advise_check: bool = True,
                   checks: tuple[str, ...] | None = None) -> None:
        """Compare one padded row ``(P_max, C)`` with scan ``index``'s stored digest or checksum.

        Args:
            index: the scan's index.
            row: its padded rows as read.
            advise_check: whether the error's advice starts with running ``--verify``.
            checks: the arrays of :data:`SCAN_CHECKS` to compare with: :attr:`read_checks`
                unless given (:meth:`PoseStore.verify` gives :attr:`scan_checks`).

        Raises:
            DamagedScanError: they differ (changed bytes, or a missing chunk file read as zeros);
                where one check of two fails and the other passes, the line names which.
        """
        count = int(self._counts[index])
        checks = self.read_checks if checks is None else checks
        failed = [k for k in checks
                  if SCAN_CHECKS[k][0](row, count).tobytes() != self._stored(k)[index].tobytes()]
        if not failed:
            return
        if len(failed) == len(checks):
            raise self._damaged(index, "does not match its checksum", check=advise_check, checks=checks)
        # Both stored values passed their fingerprints, so the scan's bytes hash to one and not the
        # other: the row, or the one value, differs from what was hashed when it was written.
        (bad,) = failed
        (good,) = (k for k in checks if k != bad)
        raise self._damaged(
            index, f"does not match its {SCAN_CHECKS[bad][1]}", check=advise_check, checks=checks,
            cause=(f"its {SCAN_CHECKS[good][1]} matches; chunk {self._chunk_key('points', index)} or its "
                   f"{SCAN_CHECKS[bad][1].split()[-1]} in {self._chunk_key(bad, index)} is damaged"),
        )

    def read_row(self, index: int, *, advise_check: bool = True, ground: bool = False) -> np.ndarray:
        """The whole padded row ``(P_max, C)`` of scan ``index`` (``ground``: of its kept ground,
        ``(G_max, C)``), unchecked.

        Raises:
            DamagedScanError: its chunk cannot be decoded.
            StoreError: its chunk file cannot be read (permissions, network).
        """
        try:
            return np.asarray((self._ground_points if ground else self._points)[index])
        except Exception as exc:  # zarr's codecs raise several types for damaged bytes
            if isinstance(exc, OSError) or _is_transport_error(exc):
                advice = "" if local_path(self.location) else f"; {remote_advice(self.location)}"
                subject = f"the ground of scan {index}" if ground else f"scan {index}"
                raise StoreError(
                    f"{self.location}: {subject} of sequence {self.name} cannot be read ({_reason(exc)}){advice}"
                ) from None
            raise self._damaged(index, "cannot be decoded", f": {_reason(exc)}", advise_check, ground=ground) from None

    @functools.cached_property
    def _ground_counts(self) -> np.ndarray:
        return self._read_array("ground_num_points")

    def ground(self, index: int, *, check: bool = True, advise_check: bool = True) -> np.ndarray:
        """The removed ground points of scan ``index`` with their normals, ``(n, C)`` float32 (the
        channels of :meth:`scan`), checked against the scan's ground digest; ``(0, C)`` for a
        sequence that keeps no ground (:attr:`has_ground`).

        Raises:
            DamagedScanError: the ground's chunk is missing, cannot be decoded or does not match
                its digest (one line naming the chunk, and what to do).
        """
        index = int(index)
        if not 0 <= index < self.num_scans:
            raise IndexError(f"scan {index} is outside sequence {self.name} of {self.num_scans} scans")
        if not self.has_ground:
            return np.zeros((0, len(self.group.attrs["channels"])), dtype=np.float32)
        row = self.read_row(index, advise_check=advise_check, ground=True)
        if check:
            self.check_ground(index, row, advise_check=advise_check)
        return row[: int(self._ground_counts[index])]

    def check_ground(self, index: int, row: np.ndarray, *, advise_check: bool = True) -> None:
        """Compare one padded ground row ``(G_max, C)`` with scan ``index``'s ground digest.

        Raises:
            DamagedScanError: they differ (changed bytes, or a missing chunk file read as zeros).
        """
        count = int(self._ground_counts[index])
        if scan_digest(row, count).tobytes() != self._content["ground_digests"][index].tobytes():
            raise self._damaged(index, "does not match its digest", check=advise_check, checks=("ground_digests",),
                                ground=True)

    def scan(self, index: int, *, check: bool = True) -> np.ndarray:
        """The valid rows of scan ``index``, ``(num_points, C)`` float32.

        Args:
            index: the scan's index in the sequence.
            check: compare the scan with its stored digest (schema 2) or checksum (schema 1)
                (``False`` only to measure what the check costs).

        Raises:
            DamagedScanError: the scan's chunk file is missing, cannot be decoded or does not match
                the scan's digest or checksum (one line naming the store, sequence, frame and
                chunk, and what to do).
        """
        index = int(index)
        if not 0 <= index < self.num_scans:
            raise IndexError(f"scan {index} is outside sequence {self.name} of {self.num_scans} scans")
        row = self.read_row(index)
        if check:
            self.check_scan(index, row)
        return row[: int(self._counts[index])]


#: Packages whose exceptions say a URL store's bytes did not arrive (the network, the server, the
#: credentials), not that the bytes that arrived are damaged.
_TRANSPORT_PACKAGES = frozenset({"aiohttp", "aiobotocore", "botocore", "s3fs", "fsspec", "gcsfs", "adlfs", "yarl"})


def _is_transport_error(exc: BaseException) -> bool:
    """Whether ``exc`` (or what caused it) came from a remote filesystem's transport rather than
    from zarr's codecs: a reading that must not be reported as damage (which says: rebuild)."""
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, ConnectionError | TimeoutError) or type(exc).__module__.split(".")[0] in _TRANSPORT_PACKAGES:
            return True
        tb = exc.__traceback__
        while tb is not None and tb.tb_next is not None:
            tb = tb.tb_next
        if tb is not None and str(tb.tb_frame.f_globals.get("__name__", "")).split(".")[0] in _TRANSPORT_PACKAGES:
            return True  # aiohttp's RuntimeErrors ("... inside a task"), say
        exc = exc.__cause__ or exc.__context__
    return False


def _read_block(array, start: int, size: int) -> np.ndarray | None:
    """Rows ``start : start + size`` of a per-scan array, or None where a chunk does not decode."""
    try:
        return np.asarray(array[start : start + size])
    except Exception:  # zarr's codecs raise several types for damaged bytes
        return None


def _reason(exc: BaseException) -> str:
    """An exception as a short phrase on one line: its type and its message's first sentence."""
    text = " ".join(str(exc).split()).split(". ")[0].rstrip(".")
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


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

    def __init__(self, location: str | Path, *, storage_options: dict | None = None):
        import zarr

        self.location = str(location)
        self.storage_options = storage_options
        check_storage_options(self.location, storage_options)
        path = local_path(self.location)
        try:
            has_root = path is None or (path / "zarr.json").is_file()
        except OSError as exc:  # permissions: not "no such store"
            raise StoreError(
                f"{os_error_line(path / 'zarr.json', exc, 'read')}; check the store's permissions"
            ) from None
        if not has_root:
            if not path.exists():
                raise StoreNotFoundError(f"{path} does not exist; create a store with 'hapose preprocess'")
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
                    f"{self.location} cannot be read ({remote_reason(exc)}); {remote_advice(self.location)}"
                ) from None
            raise StoreError(f"{os_error_line(self.location, exc, 'read')}; check the store's permissions") from None
        except FileNotFoundError:
            where = "" if path is not None else f" (no {self.location.rstrip('/')}/zarr.json)"
            raise StoreNotFoundError(
                f"{self.location} does not exist{where}; create a store with 'hapose preprocess'"
            ) from None
        except Exception as exc:
            if path is None:
                raise StoreError(
                    f"{self.location} cannot be opened ({remote_reason(exc)}); {remote_advice(self.location)}"
                ) from None
            raise StoreError(f"{self.location} cannot be opened as a zarr group ({exc})") from None
        self.attrs = dict(self.root.attrs)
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
                    f"{version}; this hapose {hapose.__version__} reads schemas {schemas}: upgrade hapose to "
                    "read it"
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
                f"sequence {name} in {self.location} is incomplete (an interrupted preprocess); "
                "re-run 'hapose preprocess' with the same arguments to finish it"
            )
        seq = self._open_sequence(name, entry)
        if require_complete:
            self.check_arrays(seq)
        return seq

    def _open_sequence(self, name: str, entry: dict) -> StoredSequence:
        try:
            group = self.root[name]
        except KeyError:
            raise IntegrityError(
                f"{self.location}: sequence {name} cannot be opened ({name}/zarr.json does not exist); "
                f"the sequence is damaged, {rebuild_advice(self.location, name, self.attrs)}"
            ) from None
        except Exception as exc:
            raise IntegrityError(
                f"{self.location}: sequence {name} cannot be opened ({name}/zarr.json: {_reason(exc)}); "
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
                cause = f"{seq.name}/{arr}/zarr.json: {_reason(exc)}"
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
        fs, root = self.root.store.fs, self.root.store.path.rstrip("/")
        try:
            # zarr's own event loop: its filesystem's connections belong to that loop
            found = _sync(fs._find(root, detail=True))
        except Exception as exc:  # the network, credentials
            raise StoreError(
                f"{self.location} cannot be listed ({remote_reason(exc)}); {remote_advice(self.location)}"
            ) from None
        prefix = len(root) + 1
        return {k[prefix:]: int(v.get("size") or 0) for k, v in found.items() if v.get("type") != "directory"}

    def size_on_disk(self) -> int | None:
        """Bytes the store occupies (all keys, metadata included); ``None`` where it cannot be listed (HTTP)."""
        sizes = self.key_sizes()
        return None if sizes is None else sum(sizes.values())

    def summary(self) -> dict:
        """Sequences, scan counts, parameters and sizes, as plain data (the sizes ``None`` for a
        store that cannot be listed: HTTP)."""
        sizes = self.key_sizes()
        array_bytes: dict[tuple[str, str], int] = {}
        for key, size in (sizes or {}).items():
            parts = key.split("/")
            if len(parts) > 2:
                array_bytes[(parts[0], parts[1])] = array_bytes.get((parts[0], parts[1]), 0) + size
        seqs = []
        raw_total = stored_total = 0
        for name in self.sequence_names:
            entry = self.attrs["sequences"][name]
            try:
                s = self.sequence(name, require_complete=False)
                self.check_arrays(s)
                raw = stored = 0
                for arr_name in PER_SCAN_ARRAYS + META_ARRAYS + GROUND_ARRAYS:
                    if arr_name in s.group:
                        arr = s.group[arr_name]
                        raw += arr.nbytes
                        stored += array_bytes.get((name, arr_name), 0)
                nvalid = s.num_points
                ok = s.array("scan_ok")
            except IntegrityError as exc:
                # Shown as damaged (a complete one) or incomplete; verify and the readers raise the line.
                seqs.append({"name": name, "complete": False, "damaged": str(exc) if entry.get("complete") else None,
                             "num_scans": int(entry.get("num_scans", 0)),
                             "missing_frames": entry.get("missing_frames", []), "has_gt": bool(entry.get("has_gt")),
                             "mean_points": 0.0, "bytes_uncompressed": 0, "bytes_stored": 0})
                continue
            raw_total += raw
            stored_total += stored
            seqs.append(
                {
                    "name": name,
                    "complete": s.complete,
                    "damaged": None,
                    "num_scans": s.num_scans,
                    "missing_frames": s.entry.get("missing_frames", []),
                    "missing_reasons": s.entry.get("missing_reasons", {}),
                    "source": s.entry.get("source", "kitti-odometry"),
                    "assumed": s.entry.get("assumed", {}),
                    "has_gt": s.has_gt,
                    "mean_points": float(nvalid[ok].mean()) if ok.any() else 0.0,
                    "max_ground_points": int(s.group.attrs.get("max_ground_points", 0)) if s.has_ground else 0,
                    "mean_ground_points": float(s._ground_counts[ok].mean()) if s.has_ground and ok.any() else 0.0,
                    "bytes_uncompressed": int(raw),
                    "bytes_stored": int(stored) if sizes is not None else None,
                }
            )
        return {
            "location": self.location,
            "schema_version": self.attrs["hapose"]["schema_version"],
            "hapose_version": self.attrs["hapose"]["hapose_version"],
            "channels": self.channels,
            "config": self.attrs["preprocess_config"],
            "sequences": seqs,
            "bytes_uncompressed": int(raw_total),
            "bytes_on_disk": sum(sizes.values()) if sizes is not None else None,
            "compression_ratio": float(raw_total / stored_total) if stored_total else float("nan"),
        }

    def verify(self, progress=None) -> dict[str, int]:
        """Read every chunk of every sequence and check it against the recorded checksums (sha256)
        and, from schema 2, digests (xxh3_64): both, so that a scan that matches only one is
        named with the one it does not match; a kept ground (schema 3) against its digests.

        Args:
            progress: optional callable ``progress(n)`` called after each scan read.

        Returns:
            Scans checked per sequence.

        Raises:
            IntegrityError: a scan, a metadata array or a shard flag does not match.
        """
        checked: dict[str, int] = {}
        for name in self.sequence_names:
            s = self.sequence(name)
            g = s.group
            done = np.asarray(g["shard_done"][:])
            if not done.all():
                raise IntegrityError(
                    f"sequence {name} is marked complete but shards {np.flatnonzero(done == 0).tolist()} are unwritten"
                )
            # before any scan is compared with them: the digests (schema 1: the checksums) and metadata
            # against the content fingerprint, then a schema-2 sequence's checksums against theirs
            for hashes in (*s.read_checks, *s.scan_checks):
                s._stored(hashes)
            S = int(g.attrs["scans_per_shard"])
            for start in range(0, s.num_scans, S):
                # a shard at a time; a chunk that does not decode: its scans one by one, to name it
                block = _read_block(s._points, start, S)
                ground = _read_block(s._ground_points, start, S) if s.has_ground else None
                for i in range(start, min(start + S, s.num_scans)):
                    row = block[i - start] if block is not None else s.read_row(i, advise_check=False)
                    s.check_scan(i, row, advise_check=False, checks=s.scan_checks)
                    if s.has_ground:
                        row = ground[i - start] if ground is not None else s.read_row(i, advise_check=False,
                                                                                      ground=True)
                        s.check_ground(i, row, advise_check=False)
                    if progress is not None:
                        progress(1)
            checked[name] = s.num_scans
        return checked
