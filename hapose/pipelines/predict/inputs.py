"""The network's input of one stored sequence, each scan read once: point samples with
per-scan seeds, and the rows the refinement registers.

Each scan is sampled by the model's :class:`~hapose.model.sampling.ScanSampler` with a seed of
(seed, scan index), so a scan looks the same in every window that holds it. Scans are read by
DataLoader workers, each of which opens the store once in its own process (a zip store's open
file cannot be shared by forked readers), every read checked against its stored digest.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from hapose.errors import DamagedScanError, HaposeError, StoreError

if TYPE_CHECKING:
    from torch.utils.data import Dataset

    from hapose.model import SampledScans, ScanSampler
    from hapose.store import StoredSequence

#: The rows the refinement registers: positions and normals, LiDAR frame.
REGISTRATION_CHANNELS = ("x", "y", "z", "nx", "ny", "nz")


@dataclass
class SequenceInput:
    """What prediction reads of one sequence.

    Attributes:
        indices: ``(K,)`` the scans read, in order (damaged ones reported and left out).
        samples: one :class:`~hapose.model.SampledScans` a point sample, each of the K scans.
        registration_rows: per scan, ``(N, 6)`` x y z nx ny nz for the refinement (its removed
            ground's rows after its own where the sequence keeps them), or None when not read.
        damaged: the store indices of the scans left out as damaged.
    """

    indices: np.ndarray
    samples: list[SampledScans]
    registration_rows: list[np.ndarray] | None = None
    damaged: list[int] = field(default_factory=list)


def sample_seed(seed: int, index: int, sample: int = 0) -> list[int]:
    """The seed of point sample ``sample`` of scan ``index``: ``[seed, index]`` for the first (so a
    scan looks the same in every window that holds it), ``[seed, index, sample]`` for the others."""
    return [int(seed), int(index)] + ([int(sample)] if sample else [])


def sample_scan(sampler: ScanSampler, rows: np.ndarray, seed: int, index: int, samples: int = 1) -> np.ndarray:
    """Scan ``index``'s valid rows -> its ``samples`` point samples, ``(samples, max(M, R), C)``."""
    return np.stack([sampler.sample_rows([rows], np.random.default_rng(sample_seed(seed, index, s)))[0]
                     for s in range(samples)])


def split_samples(sampler: ScanSampler, stacked: np.ndarray) -> list[SampledScans]:
    """``(F, samples, max(M, R), C)`` rows of :func:`sample_scan` for F scans -> one
    :class:`~hapose.model.SampledScans` a sample."""
    return [sampler.split(np.ascontiguousarray(stacked[:, s])) for s in range(stacked.shape[1])]


def sample_rows(sampler: ScanSampler, rows: Sequence[np.ndarray], indices: Sequence[int] | np.ndarray, *, seed: int = 0,
                samples: int = 1) -> list[SampledScans]:
    """In-memory scans' valid rows (scan ``indices[k]``'s are ``rows[k]``) -> the model's input,
    as :func:`read_sequence` samples stored ones."""
    return split_samples(sampler, np.stack([sample_scan(sampler, r, seed, int(i), samples)
                                            for r, i in zip(rows, indices)]))


def registration_columns(seq: StoredSequence, channels: Sequence[str]) -> list[int]:
    """The columns of :data:`REGISTRATION_CHANNELS` in a store of ``channels``.

    Raises:
        StoreError: the store keeps no normals.
    """
    channels = list(channels)
    missing = [c for c in REGISTRATION_CHANNELS if c not in channels]
    if missing:
        raise StoreError(
            f"sequence {seq.name} in {seq.location} stores no {', '.join(missing)}; --refine icp needs the normals "
            "that 'hapose preprocess' stores"
        )
    return [channels.index(c) for c in REGISTRATION_CHANNELS]


@dataclass
class _Unskippable:
    """A read error that ``--skip-bad-scans`` does not skip (the kept ground's)."""

    error: HaposeError


class _ScanReader:
    """Map-style dataset: scan ``indices[k]`` of a stored sequence -> ``(index, samples, rows)``:
    its point samples ``(samples, max(M, R), C)`` (:func:`sample_scan`) and, with ``columns``,
    its registration rows.

    In the process that made it, it reads through ``seq``; a worker process opens the store again
    (once) from ``seq.location`` and ``storage_options``. A scan that cannot be read comes back as
    its :class:`~hapose.errors.HaposeError`, as data: torch re-raises a worker's exception with the
    worker's traceback folded into its message."""

    def __init__(self, seq: StoredSequence, indices: np.ndarray, sampler: ScanSampler, seed: int, samples: int,
                 columns: list[int] | None, storage_options: dict[str, Any] | None = None):
        self.indices, self.sampler, self.seed = indices, sampler, seed
        self.samples, self.columns = samples, columns
        self.location, self.name, self.storage_options = seq.location, seq.name, storage_options
        self._seq: StoredSequence | None = seq
        self._pid = os.getpid()

    def __getstate__(self) -> dict[str, Any]:
        return {**self.__dict__, "_seq": None}

    def __len__(self) -> int:
        return len(self.indices)

    def _sequence(self) -> StoredSequence:
        if self._seq is None or self._pid != os.getpid():
            from hapose.store import PoseStore

            self._seq = PoseStore(self.location, storage_options=self.storage_options).sequence(self.name)
            self._pid = os.getpid()
        return self._seq

    def __getitem__(self, k: int) -> tuple[int, np.ndarray, np.ndarray | None] | HaposeError | _Unskippable:
        i = int(self.indices[k])
        try:
            seq = self._sequence()
            rows = seq.scan(i)
        except HaposeError as exc:
            return exc
        sampled = sample_scan(self.sampler, rows, self.seed, i, self.samples)
        if self.columns is None:
            return i, sampled, None
        if not seq.has_ground:
            return i, sampled, rows[:, self.columns]
        try:
            ground = seq.ground(i)
        except HaposeError as exc:
            return _Unskippable(exc)
        return i, sampled, np.vstack([rows[:, self.columns], ground[:, self.columns]])


def read_sequence(
    seq: StoredSequence,
    indices: np.ndarray,
    sampler: ScanSampler,
    *,
    samples: int = 1,
    seed: int = 0,
    registration_channels: Sequence[str] | None = None,
    num_workers: int = 2,
    progress: bool = False,
    on_damaged: Callable[[DamagedScanError], None] | None = None,
    storage_options: dict[str, Any] | None = None,
) -> SequenceInput:
    """The model's input for scans ``indices`` of a stored sequence, in order, each scan read once.

    Args:
        seq: the opened sequence (each DataLoader worker opens its store again, once).
        indices: ``(F,)`` store indices of the scans, in order.
        sampler: the model's sampler; each scan sampled with seed (seed, scan index), so each
            sample's ``points`` is ``(K, M, C)`` (and ``reference`` ``(K, R, C)`` for a model that
            reads one).
        samples: point samples of every scan (seeds: :func:`sample_seed`), the first the one a
            single sample gives.
        registration_channels: the store's channels, to also read the rows the refinement
            registers (:attr:`SequenceInput.registration_rows`); None: not read.
        num_workers: DataLoader worker processes (0: read in this process).
        on_damaged: None, a damaged scan raises its :class:`~hapose.errors.DamagedScanError`;
            else ``on_damaged(error)`` is called and the scan left out (``SequenceInput.damaged``).
        storage_options: a store URL's filesystem options, with which the workers open it.

    Raises:
        DamagedScanError: a damaged scan without ``on_damaged``, or damaged kept ground.
        HaposeError: none of the scans could be read; the store keeps no normals for the
            registration rows.
    """
    from torch.utils.data import DataLoader
    from tqdm.auto import tqdm

    from hapose.pipelines.loading import loader_batches

    columns = None if registration_channels is None else registration_columns(seq, registration_channels)
    reader = cast("Dataset[Any]", _ScanReader(seq, indices, sampler, seed, samples, columns, storage_options))
    loader: DataLoader[Any] = DataLoader(reader, batch_size=64, num_workers=num_workers, collate_fn=list)
    read: list[int] = []
    rows: list[np.ndarray] = []
    registration: list[np.ndarray] = []
    damaged: list[int] = []
    with loader_batches(loader) as batches:
        for batch in tqdm(batches, desc=f"read {seq.name}", total=len(loader), unit="batch", disable=not progress,
                          leave=False):
            for item in batch:
                if isinstance(item, _Unskippable):
                    raise item.error
                if isinstance(item, DamagedScanError) and on_damaged is not None:
                    on_damaged(item)
                    damaged.append(item.index)
                elif isinstance(item, HaposeError):
                    raise item
                else:
                    read.append(item[0])
                    rows.append(item[1])
                    if item[2] is not None:
                        registration.append(item[2])
    if not rows:
        raise HaposeError(f"sequence {seq.name} in {seq.location}: none of its {len(indices)} scans could be read")
    return SequenceInput(np.asarray(read, dtype=np.int64), split_samples(sampler, np.stack(rows)),
                         registration if columns is not None else None, damaged)
