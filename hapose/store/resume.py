"""Resuming a write: a sequence's record in the root attributes from its plan to its completion,
the shards left to write, and the files an interrupted run leaves behind.

A sequence is recorded (``complete: False``) before any of its shards is written; each shard task
sets its ``shard_done`` flag last, so a run started again writes only the shards not flagged, and
the record is marked complete once every flag is set.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from hapose.errors import StoreMismatchError
from hapose.store.advice import NEW_STORE_OR_OVERWRITE
from hapose.store.layout import SequenceMeta

#: Why a scan stored as not ok is missing, where the run that found it was killed before recording it.
LOST_REASON = "unusable after preprocessing (its reason was lost by an interrupted run)"


def check_same_source(entry: dict[str, Any], meta: SequenceMeta, location: str) -> None:
    """Refuse to resume a sequence recorded from other source files.

    Raises:
        StoreMismatchError: the source fingerprints differ.
    """
    if entry.get("source_fingerprint") != meta.source_fingerprint:
        raise StoreMismatchError(
            f"sequence {meta.name} in {location} was built from other source files "
            f"(fingerprint {entry.get('source_fingerprint')}, now {meta.source_fingerprint}); "
            f"{NEW_STORE_OR_OVERWRITE}"
        )


def pending_shards(shard_done: np.ndarray, n_shards: int) -> list[int]:
    """The shards of ``n_shards`` whose ``shard_done`` flag is not set, in order."""
    return [k for k in range(n_shards) if not shard_done[k]]


def planned_entry(meta: SequenceMeta) -> dict[str, Any]:
    """The record of a sequence about to be written: incomplete, its source, its missing scans."""
    return {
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
    }


def with_missing(entry: dict[str, Any], frame_ids: np.ndarray, reasons: dict[int, str]) -> dict[str, Any]:
    """``entry`` with scans (0-based index -> why) found unusable while preprocessing recorded as
    missing (``entry`` is updated in place and returned)."""
    recorded = dict(entry.get("missing_reasons", {}))
    recorded.update({str(int(frame_ids[i])): reason for i, reason in reasons.items()})
    entry["missing_reasons"] = dict(sorted(recorded.items(), key=lambda kv: int(kv[0])))
    entry["missing_frames"] = sorted({*entry.get("missing_frames", []), *(int(frame_ids[i]) for i in reasons)})
    return entry


def finished_entry(entry: dict[str, Any], fingerprints: dict[str, str], frame_ids: np.ndarray,
                   scan_ok: np.ndarray) -> dict[str, Any]:
    """``entry`` marked complete, with its fingerprints; its missing scans are the ones stored as
    not ok, and a reason a killed run could not record (its shard written, the driver gone) is
    named as such (:data:`LOST_REASON`). ``entry`` is updated in place and returned."""
    missing = [int(f) for f in frame_ids[~np.asarray(scan_ok, dtype=bool)]]
    reasons = dict(entry.get("missing_reasons", {}))
    for f in missing:
        reasons.setdefault(str(f), LOST_REASON)
    entry.update({
        "complete": True,
        **fingerprints,
        "missing_frames": missing,
        "missing_reasons": {str(f): reasons[str(f)] for f in missing},
    })
    return entry


def remove_partial_files(path: Path, leftovers: Iterable[Path], groups: Iterable[str]) -> None:
    """Delete zarr's partial files that a killed writer left in a local store: ``leftovers`` of
    its root, and every one inside the sequence ``groups`` (everything in those is hapose's)."""
    # zarr's LocalStore writes through "<key>.<uuid>.partial" files and renames them; a killed
    # writer leaves them behind. They are never read, but they would make two stores of the same
    # content differ on disk.
    found = list(leftovers)
    for name in groups:
        found += list((path / name).rglob("*.partial"))
    for leftover in found:
        leftover.unlink(missing_ok=True)
