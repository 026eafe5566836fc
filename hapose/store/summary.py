"""What ``inspect`` shows of a store: its sequences, scan counts, parameters and sizes, as plain data."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from hapose.errors import IntegrityError

if TYPE_CHECKING:
    from hapose.store.reader import PoseStore


def store_summary(store: PoseStore) -> dict[str, Any]:
    """Sequences, scan counts, parameters and sizes, as plain data (the sizes ``None`` for a
    store that cannot be listed: HTTP).

    A sequence whose arrays do not all open is listed as incomplete, and a complete one also as
    ``damaged`` with the line that names what does not open.
    """
    sizes = store.key_sizes()
    array_bytes: dict[tuple[str, str], int] = {}
    for key, size in (sizes or {}).items():
        parts = key.split("/")
        if len(parts) > 2:
            array_bytes[(parts[0], parts[1])] = array_bytes.get((parts[0], parts[1]), 0) + size
    seqs = []
    raw_total = stored_total = 0
    for name in store.sequence_names:
        entry = store.attrs["sequences"][name]
        try:
            s = store.sequence(name, require_complete=False)
            store.check_arrays(s)
            raw = stored = 0
            for arr_name, nbytes in s.nbytes_by_array().items():
                raw += nbytes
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
                "max_ground_points": s.max_ground_points if s.has_ground else 0,
                "mean_ground_points": float(s.ground_num_points[ok].mean()) if s.has_ground and ok.any() else 0.0,
                "bytes_uncompressed": int(raw),
                "bytes_stored": int(stored) if sizes is not None else None,
            }
        )
    return {
        "location": store.location,
        "schema_version": store.attrs["hapose"]["schema_version"],
        "hapose_version": store.attrs["hapose"]["hapose_version"],
        "channels": store.channels,
        "config": store.attrs["preprocess_config"],
        "sequences": seqs,
        "bytes_uncompressed": int(raw_total),
        "bytes_on_disk": sum(sizes.values()) if sizes is not None else None,
        "compression_ratio": float(raw_total / stored_total) if stored_total else float("nan"),
    }
