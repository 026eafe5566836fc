"""The network's input contract: how a scan's valid rows become its M input points (and, for
cross-scan edges, its R reference points).

Pure numpy. Training (:mod:`hapose.pipelines.train`) and prediction
(:mod:`hapose.pipelines.predict`) both sample through :class:`ScanSampler`, so a network sees the
same kind of input in both.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from hapose.model.config import ModelConfig


def farthest_point_indices(xyz: np.ndarray, num: int, start: np.ndarray) -> np.ndarray:
    """Farthest-point sampling of ``num`` rows of each of S point sets at once.

    Args:
        xyz: ``(S, n, 3)``, ``num <= n``.
        start: ``(S,)`` the first row taken of each set.

    Returns:
        ``(S, num)`` row indices in the order taken: each next one the row farthest from those
        already taken of its set.
    """
    S, n, _ = xyz.shape
    xyz = np.ascontiguousarray(xyz, dtype=np.float32)
    rows = np.arange(S)
    idx = np.empty((S, num), dtype=np.int64)
    idx[:, 0] = start
    d2 = np.full((S, n), np.inf, dtype=np.float32)
    for i in range(1, num):
        diff = xyz - xyz[rows, idx[:, i - 1]][:, None, :]
        np.minimum(d2, np.einsum("snc,snc->sn", diff, diff), out=d2)
        idx[:, i] = d2.argmax(axis=1)
    return idx


def _cell_priority(cells: np.ndarray) -> np.ndarray:
    """A fixed pseudo-random rank of integer grid cells ``(n, 3)`` (a spatial hash, uint64)."""
    c = cells.astype(np.uint64)
    with np.errstate(over="ignore"):
        h = (c[:, 0] * np.uint64(73856093)) ^ (c[:, 1] * np.uint64(19349663)) ^ (c[:, 2] * np.uint64(83492791))
        h ^= h >> np.uint64(29)
        h *= np.uint64(0xBF58476D1CE4E5B9)
        h ^= h >> np.uint64(32)
    return h


def _lead_order(idx: np.ndarray, lead: int) -> np.ndarray:
    """Rows ``idx`` (in the order a sampler took them) in increasing order, the first ``lead``
    and the rest apart: the first ``lead`` rows stay a sample of ``lead`` by the same method."""
    if not lead or lead >= len(idx):
        return np.sort(idx)
    return np.concatenate([np.sort(idx[:lead]), np.sort(idx[lead:])])


def voxel_sample(points: np.ndarray, num: int, size: float, lead: int = 0) -> np.ndarray:
    """``num`` cell means of a grid of ``size`` m cubes fixed to the sensor frame.

    Each occupied cell gives the mean of its rows (normals, columns 3-5, renormalised). Where more
    than ``num`` cells are occupied, the ``num`` of the highest fixed pseudo-random priority of
    their grid index are kept; where fewer, the cells repeat (max pooling does not see copies).
    Deterministic: the same scan gives the same points, and as the sensor moves a compact object
    stays one cell mean that moves with it, while a wall along the motion keeps the same cells.
    With ``lead``, the first ``lead`` rows are the cells of the highest priority (the
    ``voxel_sample`` of ``lead``).
    """
    cells = np.floor(points[:, :3] / size).astype(np.int64)
    # one int64 key per cell (21 bits an axis: +-1e6 cells), unique in 1-D, much faster than rows
    key = ((cells[:, 0] + (1 << 20)) << 42) | ((cells[:, 1] + (1 << 20)) << 21) | (cells[:, 2] + (1 << 20))
    _, first, inv = np.unique(key, return_index=True, return_inverse=True)
    uniq, inv = cells[first], inv.reshape(-1)
    counts = np.bincount(inv).astype(np.float64)
    means = np.stack([np.bincount(inv, weights=points[:, c]) for c in range(points.shape[1])], axis=1) / counts[:, None]
    if points.shape[1] >= 6:
        norm = np.linalg.norm(means[:, 3:6], axis=1, keepdims=True)
        means[:, 3:6] = np.where(norm > 1e-6, means[:, 3:6] / np.maximum(norm, 1e-6), means[:, 3:6])
    if lead or len(means) > num:
        order = np.argsort(_cell_priority(uniq), kind="stable")
        means = means[_lead_order(order[np.arange(num) % len(order)], lead)]
    elif len(means) < num:
        means = means[np.arange(num) % len(means)]
    return means.astype(np.float32)


def sample_scans(scans: list[np.ndarray], num: int, rng: np.random.Generator, max_range: float | None = None,
                 method: str = "random", pool: int = 4, voxel: float = 3.0, lead: int = 0) -> list[np.ndarray]:
    """``num`` rows of each scan ``(n, C)``: without replacement when ``n >= num``, else with.

    With ``max_range``, only from the rows nearer than that to the sensor (columns 0-2), or from
    the ``num`` nearest when fewer lie that near. ``method="random"`` draws them uniformly (so in
    proportion to surface area in a voxel-downsampled scan); ``"farthest"`` spreads them evenly in
    space by farthest-point sampling over a random pool of ``pool * num`` rows, which keeps the
    few points of small isolated objects (poles, trunks, car ends) that random draws mostly miss.
    The scans' farthest-point samplings run together, one vectorised pass for all of them.
    ``"voxel"`` takes cell means of a ``voxel`` m grid (:func:`voxel_sample`), no randomness.
    With ``lead``, the first ``lead`` rows of each are themselves a sample of ``lead`` by the same
    method (the first drawn, the first taken by farthest-point sampling, the cells of the highest
    priority), the rest a denser sampling of the same scan (a cross-scan reference).
    """
    if method not in ("random", "farthest", "voxel"):
        raise ValueError(f"unknown sampling method {method!r}; expected random, farthest or voxel")
    out: list[np.ndarray | None] = [None] * len(scans)
    pools: list[tuple[int, np.ndarray]] = []
    for s, points in enumerate(scans):
        if max_range is not None and len(points) > num:
            r = np.linalg.norm(points[:, :3], axis=1)
            near = r < max_range
            if near.sum() >= num:
                points = points[near]
            else:
                points = points[np.sort(np.argpartition(r, num - 1)[:num])]
        n = len(points)
        if n == 0:
            out[s] = np.zeros((num, points.shape[1]), dtype=np.float32)
        elif method == "voxel":
            out[s] = voxel_sample(points, num, voxel, lead)
        elif method == "farthest" and n > num:
            rows = rng.choice(n, size=min(n, pool * num), replace=False)
            # Scans with fewer rows than the pool repeat some: a copy of a row taken is at
            # distance 0, so it is never taken again while any other row is left.
            rows = np.concatenate([rows, rng.choice(rows, size=pool * num - len(rows))])
            pools.append((s, points[rows]))
        else:
            out[s] = points[_lead_order(rng.choice(n, size=num, replace=n < num), lead)]
    if pools:
        xyz = np.stack([p[:, :3] for _, p in pools])
        idx = farthest_point_indices(xyz, num, rng.integers(xyz.shape[1], size=len(pools)))
        for (s, p), taken in zip(pools, idx):
            out[s] = p[_lead_order(taken, lead)]
    return out  # type: ignore[return-value]


def sample_points(points: np.ndarray, num: int, rng: np.random.Generator, max_range: float | None = None,
                  method: str = "random", pool: int = 4, voxel: float = 3.0, lead: int = 0) -> np.ndarray:
    """One scan's ``num`` rows (:func:`sample_scans`)."""
    return sample_scans([points], num, rng, max_range, method, pool, voxel, lead)[0]


# Mirroring left to right in a scan's frame (y -> -y): the poses of a mirrored window are M T M.
MIRROR = np.diag([1.0, -1.0, 1.0, 1.0])


def mirror_rows(rows):
    """A copy of point rows ``(..., C)`` (numpy or torch) mirrored left to right in their frame:
    ``y`` negated, and the normals' ``ny`` when the rows hold normals (``C >= 6``)."""
    out = rows.copy() if isinstance(rows, np.ndarray) else rows.clone()
    out[..., 1] = -out[..., 1]
    if out.shape[-1] >= 6:
        out[..., 4] = -out[..., 4]
    return out


@dataclass(frozen=True)
class SampledScans:
    """A network's input for scans: the keyword arguments of
    :meth:`hapose.model.HAPoseNet.forward`, as numpy arrays or torch tensors.

    Training batches, validation and prediction pass it around whole (:meth:`stack`,
    :meth:`map`, :meth:`inputs`), so a new input of the model is a field here and nowhere else.

    Attributes:
        points: ``(..., M, C)`` float32, each scan's input points in its own LiDAR frame (x y z in
            metres, unit normals, optional reflectance).
        reference: ``(..., R, C)`` float32, each scan's denser cross-scan reference (R > M; its
            first M rows are ``points``), or None when the model reads none.
    """

    points: np.ndarray
    reference: np.ndarray | None = None

    def map(self, fn) -> SampledScans:
        """The same with ``fn`` applied to every field that is present."""
        return SampledScans(**{f.name: fn(v) for f in fields(self) if (v := getattr(self, f.name)) is not None})

    @staticmethod
    def stack(items: list[SampledScans]) -> SampledScans:
        """Items of the same model -> one with a new leading axis (a batch), as numpy arrays."""
        first = items[0]
        return SampledScans(**{
            f.name: np.stack([getattr(it, f.name) for it in items])
            for f in fields(first) if getattr(first, f.name) is not None
        })

    def mirrored(self) -> SampledScans:
        """The same scans mirrored left to right in their LiDAR frames: ``y`` and the normals'
        ``ny`` negated (columns 1 and 4), the rest kept. A window of mirrored scans is the window
        of the mirrored drive, whose poses are ``M @ T @ M`` with ``M = diag(1, -1, 1, 1)``
        (:func:`mirror_rows`)."""
        return self.map(mirror_rows)

    def inputs(self, device: str = "cpu") -> dict:
        """The keyword inputs of the network, as torch tensors on ``device``."""
        import torch

        return {f.name: torch.as_tensor(v).to(device) for f in fields(self) if (v := getattr(self, f.name)) is not None}


class ScanSampler:
    """Samples scans the way a network of config ``cfg`` reads them (``cfg.sampling``, its input
    channels and its cross-scan reference).

    With a reference of R > M points every scan is sampled once to R rows whose first M are
    themselves a sample of M by the same method (:func:`sample_scans`' ``lead``): the first M are
    the input, all R the reference.
    """

    def __init__(self, cfg: ModelConfig):
        self.cfg = cfg.sampling
        self.channels = cfg.in_channels
        self.num_points = cfg.sampling.num_points
        self.reference_points = cfg.reference_points

    def sample(self, scans: list[np.ndarray], rng: np.random.Generator) -> SampledScans:
        """``scans``: each ``(n, >= C)`` valid rows of a scan -> their :class:`SampledScans`."""
        return self.split(self.sample_rows(scans, rng))

    def sample_rows(self, scans: list[np.ndarray], rng: np.random.Generator) -> np.ndarray:
        """``scans`` -> ``(S, max(M, R), C)`` float32: the rows :meth:`split` divides. A rigid
        change of a scan's frame (an augmentation) applies to these rows as a whole."""
        lead = self.num_points if self.reference_points else 0
        rows = sample_scans(
            [s[:, : self.channels] for s in scans], self.reference_points or self.num_points, rng,
            self.cfg.max_range, self.cfg.method, self.cfg.pool, self.cfg.voxel, lead,
        )
        return np.stack(rows).astype(np.float32)

    def split(self, rows: np.ndarray) -> SampledScans:
        """Rows of :meth:`sample_rows` (any leading axes) -> the input (the first M) and the
        reference (all R, when the model reads one)."""
        if self.reference_points:
            return SampledScans(rows[..., : self.num_points, :], rows)
        return SampledScans(rows)

    def parameters(self) -> dict:
        """What decides the sampling, for run records."""
        return {**self.cfg.model_dump(mode="json"), "reference_points": self.reference_points}
