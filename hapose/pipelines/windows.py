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


def sample_points(points: np.ndarray, num: int, rng: np.random.Generator, max_range: float | None = None) -> np.ndarray:
    """``num`` rows of ``points`` ``(n, C)``: without replacement when ``n >= num``, else with.

    With ``max_range``, only from the rows nearer than that to the sensor (columns 0-2), or from
    the ``num`` nearest when fewer lie that near.
    """
    if max_range is not None and len(points) > num:
        r = np.linalg.norm(points[:, :3], axis=1)
        near = r < max_range
        if near.sum() >= num:
            points = points[near]
        else:
            points = points[np.sort(np.argpartition(r, num - 1)[:num])]
    n = len(points)
    if n == 0:
        return np.zeros((num, points.shape[1]), dtype=np.float32)
    idx = rng.choice(n, size=num, replace=n < num)
    return points[np.sort(idx)]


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


class WindowDataset:
    """Windows of a store as ``{"points": (W, M, C) float32, "poses": (W, 4, 4) float32, ...}``.

    Poses are GT ``T_velo_first_velo_k`` relative to the window's first scan.

    Args:
        location: the store.
        sequences: sequences to draw from.
        window: W.
        num_points: M points sampled per scan from its valid rows.
        sample_range: sample them within this distance of the sensor (:func:`sample_points`).
        channels: how many leading store channels to return (6: x y z nx ny nz; 7: + reflectance).
        length: items of a random-window dataset (``specs`` None).
        seed: the data seed.
        strides: frame-skipping choices (augmentation); ``(1,)`` for none.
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
        channels: int = 6,
        length: int = 0,
        seed: int = 0,
        strides: tuple[int, ...] = (1,),
        rotate_z: bool = False,
        yaw_rate: float = 0.0,
        yaw_fraction: float = 0.5,
        specs: list[WindowSpec] | None = None,
    ):
        from hapose.store import PoseStore

        self.location = str(location)
        self.window = window
        self.num_points = num_points
        self.sample_range = sample_range
        self.channels = channels
        self.seed = seed
        self.rotate_z = rotate_z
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
        pts = []
        for i in spec.indices:
            n = int(counts[int(i)])
            scan = np.asarray(g["points"][int(i), :n, : self.channels])
            pts.append(sample_points(scan, self.num_points, rng, self.sample_range))
        points = np.stack(pts).astype(np.float32)  # (W, M, C)
        P = self._poses[spec.sequence][spec.indices]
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
        return {
            "points": points,
            "poses": poses.astype(np.float32),
            "sequence": spec.sequence,
            "start": spec.start,
            "stride": spec.stride,
        }
