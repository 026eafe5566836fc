"""Windows of consecutive scans read from a store, as a torch Dataset.

Every item is determined by (seed, index) alone, so the data a run sees do not depend on the
number of DataLoader workers, and a resumed run sees exactly what the uninterrupted run would
have seen.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hapose.errors import HaposeError, StoreError
from hapose.geometry import relative_to_first
from hapose.model.config import ModelConfig
from hapose.model.sampling import SampledScans, ScanSampler
from hapose.pipelines.train.augment import WindowAugmenter
from hapose.pipelines.train.config import AugmentConfig


@dataclass(frozen=True)
class WindowSpec:
    """One window: scans ``start, start + stride, ...`` (``window`` of them) of a sequence."""

    sequence: str
    start: int
    stride: int
    window: int

    @property
    def indices(self) -> np.ndarray:
        return self.start + self.stride * np.arange(self.window)


def valid_starts(scan_ok: np.ndarray, window: int, stride: int) -> np.ndarray:
    """Start indices whose window of ``window`` scans at ``stride`` has no missing scan."""
    F = len(scan_ok)
    span = (window - 1) * stride
    if F <= span:
        return np.zeros(0, dtype=np.int64)
    starts = np.arange(F - span)
    ok = np.ones(len(starts), dtype=bool)
    for k in range(window):
        ok &= scan_ok[starts + k * stride]
    return starts[ok]


class WindowDataset:
    """Windows of a store as ``{"scans": SampledScans, "poses": (W, 4, 4) float32, ...}``.

    ``scans`` is the network's input (:class:`~hapose.model.sampling.SampledScans`: ``points``
    ``(W, M, C)`` float32, and the denser cross-scan reference of a model that reads one);
    ``poses`` are GT ``T_first_k``. Scans are read through
    :meth:`hapose.store.StoredSequence.scan` and sampled by the model's
    :class:`~hapose.model.sampling.ScanSampler`.

    Args:
        location: the store.
        sequences: sequences to draw from.
        model: the network config the windows feed (window, sampling, channels).
        augment: the augmentations (:class:`~hapose.pipelines.train.augment.WindowAugmenter`);
            default none. Its strides are the frame-skipping choices, drawn uniformly (repeat one
            to weigh it); stride 0 is a stopped car (one scan W times, each copy sampled anew, GT
            all identity).
        length: items of a random-window dataset (``specs`` None).
        seed: the data seed.
        specs: fixed windows instead of random ones (validation, benchmarks).
        storage_options: the filesystem's options for a store URL (endpoint, credentials).
    """

    def __init__(self, location: str, sequences: list[str], model: ModelConfig, *,
                 augment: AugmentConfig | None = None, length: int = 0, seed: int = 0,
                 specs: list[WindowSpec] | None = None, storage_options: dict | None = None):
        from hapose.store import PoseStore

        self.location = str(location)
        self.storage_options = storage_options
        self.window = model.window
        self.sampler = ScanSampler(model)
        augment = augment or AugmentConfig.off()
        self.augment = WindowAugmenter(augment)
        self.seed = seed
        self.specs = specs
        store = PoseStore(self.location, storage_options=storage_options)
        self.sequences = list(sequences)
        self._poses = {}
        starts = {}
        for name in self.sequences:
            seq = store.sequence(name)
            if not seq.has_gt:
                raise StoreError(f"sequence {name} in {self.location} has no ground truth; training needs GT poses")
            self._poses[name] = seq.poses_velo
            ok = seq.array("scan_ok")
            for s in augment.strides:
                starts[(name, s)] = valid_starts(ok, self.window, s)
        self._starts = starts
        self.strides = tuple(s for s in augment.strides if any(len(starts[(n, s)]) for n in self.sequences))
        self.length = len(specs) if specs is not None else length
        self._opened: dict = {}  # StoredSequence by name, opened lazily in each DataLoader worker

    def __len__(self) -> int:
        return self.length

    def _sequence(self, name: str):
        if name not in self._opened:
            from hapose.store import PoseStore

            self._opened[name] = PoseStore(self.location, storage_options=self.storage_options).sequence(name)
        return self._opened[name]

    def spec(self, index: int, rng: np.random.Generator) -> WindowSpec:
        if self.specs is not None:
            return self.specs[index]
        stride = int(rng.choice(self.strides))
        counts = np.array([len(self._starts[(n, stride)]) for n in self.sequences], dtype=np.float64)
        name = self.sequences[int(rng.choice(len(self.sequences), p=counts / counts.sum()))]
        starts = self._starts[(name, stride)]
        return WindowSpec(name, int(starts[rng.integers(len(starts))]), stride, self.window)

    def __getitem__(self, index: int) -> dict | WorkerFailure:
        try:
            return self._item(index)
        except HaposeError as exc:
            from torch.utils.data import get_worker_info

            if get_worker_info() is None:
                raise
            return WorkerFailure(exc)

    def _item(self, index: int) -> dict:
        rng = np.random.default_rng([self.seed, int(index)])
        spec = self.spec(index, rng)
        seq = self._sequence(spec.sequence)
        indices = self.augment.order(spec.indices, rng)
        rows = self.sampler.sample_rows([seq.scan(int(i)) for i in indices], rng)
        T_first_k = relative_to_first(self._poses[spec.sequence][indices])
        rows, T_first_k = self.augment(rows, T_first_k, rng)
        return {"scans": self.sampler.split(rows), "poses": T_first_k.astype(np.float32), "sequence": spec.sequence,
                "start": spec.start, "stride": spec.stride}


class WorkerFailure:
    """A :class:`~hapose.errors.HaposeError` (a damaged scan, say) raised while a DataLoader worker
    built an item, carried to the main process as data: torch re-raises a worker's exception with
    the worker's traceback folded into its message, which would no longer be the one line."""

    def __init__(self, error: HaposeError):
        self.error = error


def raise_worker_failures(loader):
    """The batches of ``loader``, raising in this process the error a worker carried as a
    :class:`WorkerFailure`. Its workers stop when this generator ends, raises or is closed."""
    from hapose.pipelines.loading import loader_batches

    with loader_batches(loader) as batches:
        for batch in batches:
            if isinstance(batch, WorkerFailure):
                raise batch.error
            yield batch


def collate(items: list[dict]) -> dict | WorkerFailure:
    """Items of :class:`WindowDataset` -> a batch: ``scans`` (:class:`SampledScans` of torch
    tensors ``(B, W, ...)``), ``poses`` ``(B, W, 4, 4)``, lists of the rest (the first
    :class:`WorkerFailure` instead, when an item is one)."""
    import torch

    failure = next((it for it in items if isinstance(it, WorkerFailure)), None)
    if failure is not None:
        return failure

    return {
        "scans": SampledScans.stack([it["scans"] for it in items]).map(torch.from_numpy),
        "poses": torch.from_numpy(np.stack([it["poses"] for it in items])),
        **{key: [it[key] for it in items] for key in ("sequence", "start", "stride")},
    }
