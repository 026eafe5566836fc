"""Reading the store: validated open, per-sequence access, summary and integrity checks."""

from __future__ import annotations

import asyncio
import functools
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hapose.errors import IntegrityError, StoreError, StoreNotFoundError
from hapose.preprocess.config import PreprocessConfig
from hapose.store.location import local_path, open_zarr_store
from hapose.store.schema import (
    FORMAT_NAME,
    META_ARRAYS,
    PER_SCAN_ARRAYS,
    SCHEMA_VERSION,
    content_fingerprint,
    scan_checksum,
)

logger = logging.getLogger(__name__)


@dataclass
class StoredSequence:
    """One sequence of a store; per-scan data are read lazily from zarr.

    Attributes:
        name: sequence name.
        entry: its record in the root attributes (completion, fingerprints, missing frames).
        group: the zarr group.
    """

    name: str
    entry: dict
    group: object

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
        """The zarr array ``(F, P_max, C)`` float32; index it to read."""
        return self.group["points"]

    def array(self, name: str) -> np.ndarray:
        """A whole small array (``num_points``, ``poses``, ``timestamps``, ...) as numpy."""
        if name not in self.group:
            raise StoreError(f"sequence {self.name} has no array {name!r}")
        return np.asarray(self.group[name][...])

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

    def scan(self, index: int) -> np.ndarray:
        """The valid rows of scan ``index``, ``(num_points, C)`` float32."""
        n = int(self._counts[index])
        return np.asarray(self.group["points"][index, :n])


class PoseStore:
    """A hapose store opened for reading.

    Raises:
        StoreNotFoundError: nothing is at ``location``.
        StoreError: it is not a hapose store, or of another schema version.
    """

    def __init__(self, location: str | Path, *, storage_options: dict | None = None):
        import zarr

        self.location = str(location)
        path = local_path(self.location)
        if path is not None and not (path / "zarr.json").is_file():
            if not path.exists():
                raise StoreNotFoundError(f"{path} does not exist; create a store with 'hapose preprocess'")
            raise StoreError(f"{path} has no zarr.json; it is not a hapose store")
        try:
            self.root = zarr.open_group(
                open_zarr_store(self.location, read_only=True, storage_options=storage_options), mode="r"
            )
        except FileNotFoundError:
            raise StoreNotFoundError(
                f"{self.location} does not exist; create a store with 'hapose preprocess'"
            ) from None
        except Exception as exc:
            raise StoreError(f"{self.location} cannot be opened as a zarr group ({exc})") from None
        self.attrs = dict(self.root.attrs)
        meta = self.attrs.get("hapose", {})
        if meta.get("format") != FORMAT_NAME:
            raise StoreError(f"{self.location} is not a hapose store (no 'hapose' format attribute)")
        if meta.get("schema_version") != SCHEMA_VERSION:
            raise StoreError(
                f"{self.location} has store schema {meta.get('schema_version')}; "
                f"this hapose reads schema {SCHEMA_VERSION}"
            )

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
        return StoredSequence(name=name, entry=entry, group=self.root[name])

    def size_on_disk(self) -> int:
        """Bytes the store occupies (all keys, metadata included)."""
        path = local_path(self.location)
        if path is not None:
            return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
        return int(asyncio.run(self.root.store.getsize_prefix("")))

    def summary(self) -> dict:
        """Sequences, scan counts, parameters and sizes, as plain data."""
        seqs = []
        raw_total = stored_total = 0
        for name in self.sequence_names:
            s = self.sequence(name, require_complete=False)
            raw = stored = 0
            for arr_name in PER_SCAN_ARRAYS + META_ARRAYS:
                if arr_name in s.group:
                    arr = s.group[arr_name]
                    raw += arr.nbytes
                    stored += arr.nbytes_stored()
            raw_total += raw
            stored_total += stored
            nvalid = s.num_points
            ok = s.array("scan_ok")
            seqs.append(
                {
                    "name": name,
                    "complete": s.complete,
                    "num_scans": s.num_scans,
                    "missing_frames": s.entry.get("missing_frames", []),
                    "missing_reasons": s.entry.get("missing_reasons", {}),
                    "has_gt": s.has_gt,
                    "mean_points": float(nvalid[ok].mean()) if ok.any() else 0.0,
                    "bytes_uncompressed": int(raw),
                    "bytes_stored": int(stored),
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
            "bytes_on_disk": int(self.size_on_disk()),
            "compression_ratio": float(raw_total / stored_total) if stored_total else float("nan"),
        }

    def verify(self, progress=None) -> dict[str, int]:
        """Read every chunk of every sequence and check it against the recorded checksums.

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
            sums = np.asarray(g["checksums"][:])
            counts = s.num_points
            S = int(g.attrs["scans_per_shard"])
            for start in range(0, s.num_scans, S):
                block = np.asarray(g["points"][start : start + S])
                for j in range(len(block)):
                    i = start + j
                    if not np.array_equal(scan_checksum(block[j], counts[i]), sums[i]):
                        raise IntegrityError(
                            f"{self.location}/{name}/points: scan {i} (frame {int(g['frame_ids'][i])}) "
                            "does not match its checksum; the store is damaged, re-run preprocess with --overwrite"
                        )
                    if progress is not None:
                        progress(1)
            meta = {k: np.asarray(g[k][:]) for k in META_ARRAYS if k in g}
            if content_fingerprint(sums, meta) != s.entry.get("content_fingerprint"):
                raise IntegrityError(
                    f"{self.location}/{name}: content fingerprint does not match the recorded "
                    f"{s.entry.get('content_fingerprint')}; the store is damaged, re-run preprocess with --overwrite"
                )
            checked[name] = s.num_scans
        return checked
