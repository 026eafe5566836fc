"""``inspect --verify``: read every chunk of a store and check it against its recorded hashes."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from hapose.errors import IntegrityError

if TYPE_CHECKING:
    from hapose.store.reader import PoseStore


def verify_store(store: PoseStore, progress: Callable[[int], object] | None = None) -> dict[str, int]:
    """Read every chunk of every sequence and check it against the recorded checksums (sha256)
    and, from schema 2, digests (xxh3_64): both, so that a scan that matches only one is
    named with the one it does not match; a kept ground (schema 3) against its digests.

    Args:
        store: the opened store.
        progress: optional callable ``progress(n)`` called after each scan read.

    Returns:
        Scans checked per sequence.

    Raises:
        IntegrityError: a scan, a metadata array or a shard flag does not match.
    """
    checked: dict[str, int] = {}
    for name in store.sequence_names:
        s = store.sequence(name)
        unwritten = s.unwritten_shards()
        if unwritten:
            raise IntegrityError(f"sequence {name} is marked complete but shards {unwritten} are unwritten")
        # before any scan is compared with them: the digests (schema 1: the checksums) and metadata
        # against the content fingerprint, then a schema-2 sequence's checksums against theirs
        s.check_fingerprints()
        S = s.scans_per_shard
        for start in range(0, s.num_scans, S):
            # a shard at a time; a chunk that does not decode: its scans one by one, to name it
            block = s.read_block(start, S)
            ground = s.read_block(start, S, ground=True) if s.has_ground else None
            for i in range(start, min(start + S, s.num_scans)):
                row = block[i - start] if block is not None else s.read_row(i, advise_check=False)
                s.check_scan(i, row, advise_check=False, checks=s.scan_checks)
                if s.has_ground:
                    row = ground[i - start] if ground is not None else s.read_row(i, advise_check=False, ground=True)
                    s.check_ground(i, row, advise_check=False)
                if progress is not None:
                    progress(1)
        checked[name] = s.num_scans
    return checked
