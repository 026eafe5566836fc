"""Windows of consecutive scans read from a store, as a torch Dataset.

Every item is determined by (seed, index) alone, so the data a run sees do not depend on the
number of DataLoader workers, and a resumed run sees exactly what the uninterrupted run would
have seen.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hapose.errors import StoreError
from hapose.geometry import inverse, make_se3, rotation_about_axis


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


def apply_yaw_rate(points: np.ndarray, poses: np.ndarray, omega: float) -> tuple[np.ndarray, np.ndarray]:
    """Turn scan k of a window by ``omega * k`` about its z axis, points and GT alike.

    A rigid change of each scan's frame, so the scans stay exactly consistent: scan k's new
    frame k' has ``p_k' = R_k p_k`` and ``T_1_k' = T_1_k @ inv(R_k)`` (``R_0`` is the identity, so the
    first scan and its frame are unchanged). It adds the turning windows that drives have few of.

    Args:
        points: ``(W, M, C)`` x y z, then normals in channels 3-5 when ``C >= 6``.
        poses: ``(W, 4, 4)`` ``T_1_k``.
        omega: radians per scan.

    Returns:
        New ``(points, poses)``.
    """
    points = points.copy()
    poses = poses.copy()
    for k in range(1, len(points)):
        R = rotation_about_axis(np.array([0.0, 0.0, 1.0]), omega * k)
        Rf = R.T.astype(points.dtype)
        points[k, :, :3] = points[k, :, :3] @ Rf
        if points.shape[-1] >= 6:
            points[k, :, 3:6] = points[k, :, 3:6] @ Rf
        poses[k] = poses[k] @ make_se3(R.T, np.zeros(3))
    return points, poses


def apply_speed(points: np.ndarray, poses: np.ndarray, velocity: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Move scan k's frame by ``velocity * k`` (in its own axes), points and GT alike.

    The translation counterpart of :func:`apply_yaw_rate`: scan k's new frame k' has its origin at
    ``d_k = velocity * k`` in frame k, so ``p_k' = p_k - d_k`` and ``T_1_k' = T_1_k @ [I | d_k]``; the
    first scan is unchanged and the window stays exactly consistent. It gives every scene every
    speed, so what a scene looks like no longer tells how fast the car went there.

    Args:
        points: ``(W, M, C)`` x y z first (normals do not change).
        poses: ``(W, 4, 4)`` ``T_1_k``.
        velocity: ``(3,)`` metres per scan.

    Returns:
        New ``(points, poses)``.
    """
    points = points.copy()
    poses = poses.copy()
    for k in range(1, len(points)):
        d = np.asarray(velocity, dtype=np.float64) * k
        points[k, :, :3] -= d.astype(points.dtype)
        poses[k] = poses[k] @ make_se3(np.eye(3), d)
    return points, poses


def sampling_kwargs(mcfg) -> dict:
    """How a network of config ``mcfg`` (a :class:`hapose.model.ModelConfig`) samples its points,
    as the keywords of :class:`WindowDataset` and :func:`hapose.pipelines.predict.read_sampled_scans`
    beside ``num_points=mcfg.sampled_points``."""
    lead = mcfg.num_points if mcfg.sampled_points > mcfg.num_points else 0
    return {"sample_range": mcfg.sample_range, "sampling": mcfg.sampling, "sampling_pool": mcfg.sampling_pool,
            "sampling_voxel": mcfg.sampling_voxel, "lead": lead}


class WindowDataset:
    """Windows of a store as ``{"points": (W, M, C) float32, "poses": (W, 4, 4) float32, ...}``.

    Poses are GT ``T_velo_first_velo_k`` relative to the window's first scan.

    Args:
        location: the store.
        sequences: sequences to draw from.
        window: W.
        num_points: M points sampled per scan from its valid rows.
        sample_range: sample them within this distance of the sensor (:func:`sample_points`).
        sampling, sampling_pool, sampling_voxel, lead: how (:func:`sample_scans`' ``method``,
            ``pool``, ``voxel`` and ``lead``).
        channels: how many leading store channels to return (6: x y z nx ny nz; 7: + reflectance).
        length: items of a random-window dataset (``specs`` None).
        seed: the data seed.
        strides: frame-skipping choices (augmentation), drawn uniformly (repeat one to weigh
            it); ``(1,)`` for none. Stride 0 is a stopped car: one scan W times, each copy sampled
            anew, GT all identity.
        reverse: the share of windows played backwards (scans last to first, GT alike).
        speed: in a share ``speed_fraction`` of the windows, move scan k's frame forward by
            ``v * k`` with ``v`` uniform in ``[-speed, speed]`` m (:func:`apply_speed`).
        rotate_z: apply one random rotation about z per window to points and GT alike.
        yaw_rate: in a share ``yaw_fraction`` of the windows, turn scan k by ``omega * k`` about z
            with ``omega`` uniform in ``[-yaw_rate, yaw_rate]`` (:func:`apply_yaw_rate`).
        specs: fixed windows instead of random ones (validation, prediction).
    """

    def __init__(
        self,
        location: str,
        sequences: list[str],
        *,
        window: int,
        num_points: int,
        sample_range: float | None = None,
        sampling: str = "random",
        sampling_pool: int = 4,
        sampling_voxel: float = 3.0,
        lead: int = 0,
        channels: int = 6,
        length: int = 0,
        seed: int = 0,
        strides: tuple[int, ...] = (1,),
        rotate_z: bool = False,
        reverse: float = 0.0,
        speed: float = 0.0,
        speed_fraction: float = 1.0,
        yaw_rate: float = 0.0,
        yaw_fraction: float = 0.5,
        specs: list[WindowSpec] | None = None,
    ):
        from hapose.store import PoseStore

        self.location = str(location)
        self.window = window
        self.num_points = num_points
        self.sample_range = sample_range
        self.sampling, self.sampling_pool, self.sampling_voxel = sampling, sampling_pool, sampling_voxel
        self.lead = lead
        self.channels = channels
        self.seed = seed
        self.rotate_z = rotate_z
        self.reverse = reverse
        self.speed, self.speed_fraction = speed, speed_fraction
        self.yaw_rate = yaw_rate
        self.yaw_fraction = yaw_fraction
        self.specs = specs
        ps = PoseStore(self.location)
        self.sequences = list(sequences)
        self._scan_ok = {}
        self._poses = {}
        for name in self.sequences:
            seq = ps.sequence(name)
            if not seq.has_gt:
                raise StoreError(f"sequence {name} in {self.location} has no ground truth; training needs GT poses")
            self._scan_ok[name] = seq.array("scan_ok")
            self._poses[name] = seq.poses
        self._starts = {
            (name, s): valid_starts(self._scan_ok[name], window, s) for name in self.sequences for s in strides
        }
        self.strides = tuple(s for s in strides if any(len(self._starts[(n, s)]) for n in self.sequences))
        self.length = len(specs) if specs is not None else length
        self._root = None  # opened lazily in each DataLoader worker

    @classmethod
    def for_model(cls, location: str, sequences: list[str], mcfg, **kw) -> "WindowDataset":
        """The dataset that feeds a network of config ``mcfg`` (a :class:`hapose.model.ModelConfig`):
        its window, point count, sampling and input channels; ``kw`` as for the constructor."""
        return cls(location, sequences, window=mcfg.window, num_points=mcfg.sampled_points, channels=mcfg.in_channels,
                   **sampling_kwargs(mcfg), **kw)

    def num_windows(self, stride: int = 1) -> int:
        return sum(len(self._starts.get((n, stride), [])) for n in self.sequences)

    def __len__(self) -> int:
        return self.length

    def _group(self, name: str):
        if self._root is None:
            from hapose.store import PoseStore

            self._root = PoseStore(self.location).root
        return self._root[name]

    def spec(self, index: int, rng: np.random.Generator) -> WindowSpec:
        if self.specs is not None:
            return self.specs[index]
        stride = int(rng.choice(self.strides))
        counts = np.array([len(self._starts[(n, stride)]) for n in self.sequences], dtype=np.float64)
        name = self.sequences[int(rng.choice(len(self.sequences), p=counts / counts.sum()))]
        starts = self._starts[(name, stride)]
        return WindowSpec(name, int(starts[rng.integers(len(starts))]), stride, self.window)

    def __getitem__(self, index: int) -> dict:
        rng = np.random.default_rng([self.seed, int(index)])
        spec = self.spec(index, rng)
        g = self._group(spec.sequence)
        counts = g["num_points"]
        indices = spec.indices
        if self.reverse and rng.random() < self.reverse:
            indices = indices[::-1]
        scans = [np.asarray(g["points"][int(i), : int(counts[int(i)]), : self.channels]) for i in indices]
        pts = sample_scans(scans, self.num_points, rng, self.sample_range, self.sampling, self.sampling_pool,
                           self.sampling_voxel, self.lead)
        points = np.stack(pts).astype(np.float32)  # (W, M, C)
        P = self._poses[spec.sequence][indices]
        poses = np.linalg.inv(P[0]) @ P
        if self.rotate_z:
            R = rotation_about_axis(np.array([0.0, 0.0, 1.0]), rng.uniform(-np.pi, np.pi))
            points[..., :3] = points[..., :3] @ R.T.astype(np.float32)
            points[..., 3:6] = points[..., 3:6] @ R.T.astype(np.float32)
            # Rotating every scan's sensor frame by R conjugates the relative poses.
            T = make_se3(R, np.zeros(3))
            poses = T @ poses @ inverse(T)
        if self.yaw_rate and rng.random() < self.yaw_fraction:
            points, poses = apply_yaw_rate(points, poses, rng.uniform(-self.yaw_rate, self.yaw_rate))
        if self.speed and rng.random() < self.speed_fraction:
            points, poses = apply_speed(points, poses, np.array([rng.uniform(-self.speed, self.speed), 0.0, 0.0]))
        return {
            "points": points,
            "poses": poses.astype(np.float32),
            "sequence": spec.sequence,
            "start": spec.start,
            "stride": spec.stride,
        }
