"""One stored sequence: lazy reads of its arrays and scans, each checked against its digests and
fingerprints, and the one-line errors that name what is damaged."""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from hapose.errors import DamagedScanError, HaposeError, IntegrityError, StoreError
from hapose.store.advice import damage_advice, remote_advice
from hapose.store.location import local_path
from hapose.store.nodes import child_array, node_attrs, sync
from hapose.store.schema import (
    GROUND_ARRAYS,
    META_ARRAYS,
    PER_SCAN_ARRAYS,
    SCHEMA_VERSION,
    checksums_fingerprint,
    content_fingerprint,
    read_hashes,
    scan_checksum,
    scan_digest,
)
from hapose.store.transport import error_phrase, is_transport_error

if TYPE_CHECKING:
    import zarr

#: The per-scan checks, by the array that holds them: what they compute and what they are called.
SCAN_CHECKS: dict[str, tuple[Callable[[np.ndarray, int], np.ndarray], str]] = {
    "checksums": (scan_checksum, "sha256 checksum"),
    "digests": (scan_digest, "xxh3_64 digest"),
}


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
        schema_version: the store's schema: 2 and 3 have per-scan ``digests``, 1 only ``checksums``.
    """

    name: str
    entry: dict[str, Any]
    group: zarr.Group
    location: str = ""
    store_attrs: dict[str, Any] = field(default_factory=dict)
    schema_version: int = SCHEMA_VERSION

    # --- what the sequence holds ------------------------------------------------------------------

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
        return self.schema_version >= 3 and self.max_ground_points > 0

    @property
    def max_ground_points(self) -> int:
        """G_max, the rows of a scan's kept ground (0 where none is kept or the schema has none)."""
        return int(node_attrs(self.group).get("max_ground_points", 0))

    @property
    def scans_per_shard(self) -> int:
        """S, the scans of one shard of ``points`` (and of one chunk of each per-scan array)."""
        return int(node_attrs(self.group)["scans_per_shard"])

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
    def points(self) -> zarr.Array:
        """The zarr array ``(F, P_max, C)`` float32; index it to read (unchecked: see :meth:`scan`)."""
        return child_array(self.group, "points")

    def nbytes_by_array(self) -> dict[str, int]:
        """Uncompressed bytes of each per-scan, metadata and ground array the sequence holds."""
        return {k: child_array(self.group, k).nbytes for k in PER_SCAN_ARRAYS + META_ARRAYS + GROUND_ARRAYS
                if k in self.group}

    def unwritten_shards(self) -> list[int]:
        """The shards whose ``shard_done`` flag is not set (none in a complete sequence)."""
        done = np.asarray(child_array(self.group, "shard_done")[:])
        return np.flatnonzero(done == 0).tolist()

    @functools.cached_property
    def _points(self) -> zarr.Array:
        return child_array(self.group, "points")

    @functools.cached_property
    def _ground_points(self) -> zarr.Array:
        return child_array(self.group, "ground_points")

    # --- whole arrays, checked against the fingerprints -------------------------------------------

    def array(self, name: str) -> np.ndarray:
        """A whole small array (``num_points``, ``poses``, ``timestamps``, ...) as numpy; the
        digests (from schema 2; the checksums in schema 1) and the metadata arrays are first checked
        against the sequence's content fingerprint, the checksums of a sequence with digests against
        their own."""
        if name not in self.group:
            raise StoreError(f"sequence {self.name} has no array {name!r}")
        if self.complete and name in self._fingerprinted:
            return self._content[name].copy()
        if self.complete and name == "checksums":
            return self._checksums.copy()
        return self._read_array(name)

    def _read_array(self, name: str) -> np.ndarray:
        arr = child_array(self.group, name)
        try:
            return np.asarray(arr[...])
        except Exception as exc:  # zarr's codecs raise several types for damaged bytes
            if is_transport_error(exc):
                raise StoreError(
                    f"{self.location}: {self.name}/{name} of sequence {self.name} cannot be read "
                    f"({error_phrase(exc)}); {remote_advice(self.location)}"
                ) from None
            # Find the chunk file that is damaged, to name it.
            for coords in np.ndindex(*arr.cdata_shape):
                key = arr.metadata.encode_chunk_key(coords)
                try:
                    arr.get_block_selection(coords)
                except Exception as chunk_exc:
                    raise IntegrityError(
                        f"{self.location}: chunk {self.name}/{name}/{key} of sequence {self.name} is damaged "
                        f"({error_phrase(chunk_exc)}); {self.advice()}"
                    ) from None
            raise IntegrityError(
                f"{self.location}: {self.name}/{name} of sequence {self.name} cannot be read ({error_phrase(exc)}); "
                f"{self.advice()}"
            ) from None

    def advice(self, check: bool = True) -> str:
        """What to do about damage: check the whole store, rebuild the sequence."""
        return damage_advice(self.location, self.name, self.store_attrs, check)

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
        """The checksums of a sequence with digests (from schema 2), checked against their recorded
        fingerprint (the content fingerprint covers the digests, which reads check; only
        :meth:`PoseStore.verify` needs these)."""
        got = self._read_array("checksums")
        recorded = self.entry.get("checksums_fingerprint")
        if recorded is not None and checksums_fingerprint(got) != recorded:
            raise IntegrityError(
                f"{self.location}: the checksums fingerprint does not match sequence {self.name}'s checksums "
                f"({self._missing_chunk(['checksums']) or 'they changed'}); {self.advice(False)}"
            )
        return got

    def check_fingerprints(self) -> None:
        """Check the per-scan hashes a read compares with (:attr:`read_checks`) and all those the
        sequence holds (:attr:`scan_checks`), with the metadata arrays, against their recorded
        fingerprints: before any scan is compared with them.

        Raises:
            IntegrityError: one of them changed, or a chunk file of them is missing.
        """
        for hashes in (*self.read_checks, *self.scan_checks):
            self._stored(hashes)

    def _missing_chunk(self, arrays: Iterable[str]) -> str | None:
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
        arr = child_array(self.group, name)
        return [arr.metadata.encode_chunk_key(c) for c in np.ndindex(*arr.cdata_shape)]

    def _exists(self, key: str) -> bool:
        return bool(sync(self.group.store.exists(key)))

    @property
    def num_points(self) -> np.ndarray:
        return self.array("num_points")

    @property
    def ground_num_points(self) -> np.ndarray:
        """``(F,)`` int32, the valid rows of each scan's kept ground (:attr:`has_ground` only)."""
        return self._ground_counts.copy()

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

    @functools.cached_property
    def _ground_counts(self) -> np.ndarray:
        return self._read_array("ground_num_points")

    # --- scans ------------------------------------------------------------------------------------

    def _frame(self, index: int) -> int:
        try:
            return int(self.array("frame_ids")[index])
        except HaposeError:
            return index

    def _chunk_key(self, array: str, index: int) -> str:
        """The key (relative to the store) of the chunk file of ``array`` holding scan ``index``:
        the shard for ``points``."""
        arr = self._points if array == "points" else child_array(self.group, array)
        S = self.scans_per_shard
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
            if isinstance(exc, OSError) or is_transport_error(exc):
                advice = "" if local_path(self.location) else f"; {remote_advice(self.location)}"
                subject = f"the ground of scan {index}" if ground else f"scan {index}"
                raise StoreError(
                    f"{self.location}: {subject} of sequence {self.name} cannot be read ({error_phrase(exc)}){advice}"
                ) from None
            raise self._damaged(index, "cannot be decoded", f": {error_phrase(exc)}", advise_check,
                                ground=ground) from None

    def read_block(self, start: int, size: int, *, ground: bool = False) -> np.ndarray | None:
        """Padded rows ``start : start + size`` (a shard's scans; ``ground``: their kept ground),
        unchecked, or ``None`` where a chunk does not decode (:meth:`read_row` then names it)."""
        rows = self._ground_points if ground else self._points
        try:
            return np.asarray(rows[start : start + size])
        except Exception:  # zarr's codecs raise several types for damaged bytes
            return None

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
            return np.zeros((0, len(node_attrs(self.group)["channels"])), dtype=np.float32)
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
            check: compare the scan with its stored digest (from schema 2) or checksum (schema 1)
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
