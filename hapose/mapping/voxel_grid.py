"""A running voxel grid: per occupied voxel the sum of the points that fell in it (and of one value
per point, e.g. reflectance) and their count, so a map's memory grows with the space it covers,
not with the number of scans merged into it."""

from __future__ import annotations

import numpy as np

#: Bits per axis of a packed voxel key: three signed 21-bit indices fill 63 bits of an int64.
KEY_BITS = 21
_OFFSET = 1 << (KEY_BITS - 1)
_MASK = (1 << KEY_BITS) - 1


def max_coordinate(voxel_size: float) -> float:
    """The largest ``|x|``, ``|y|`` or ``|z|`` (m) a :class:`VoxelGrid` of this voxel edge can hold:
    about ``2**20`` voxels either side of the origin (about 210 km at 0.2 m)."""
    return (_OFFSET - 2) * float(voxel_size)


class VoxelGrid:
    """Per occupied voxel of edge ``voxel_size``: the sum of its points, of their values, and their
    count; :meth:`means` gives one point (and value) per voxel.

    Points are reduced per :meth:`add` call (one ``np.unique`` over the call's voxel keys) and the
    reductions are kept aside until they hold ``max(flush_rows, voxels / 4)`` rows, then merged
    into the sorted grid in one pass (``np.searchsorted`` and one copy, linear in the grid's
    size; waiting for a quarter of the grid keeps the merges' total time linear in the rows). So
    memory is the grid (40 bytes a voxel, 48 with values; twice that while a merge copies it) plus
    the pending rows (the same per row) plus one call's points, however many calls repeat the same
    voxels.

    Voxel ``(i, j, k)`` holds the points with ``floor(p / voxel_size) == (i, j, k)``; voxels come
    out sorted by ``(i, j, k)``, so the same points give the same map in any number of calls (up
    to the order of floating-point sums).

    Args:
        voxel_size: the voxel edge (m), positive.
        with_values: every :meth:`add` then takes one value per point (reflectance) and
            :meth:`means` returns their per-voxel means too.
        flush_rows: pending reduced rows that trigger a merge (or a quarter of the grid, if more).

    Raises:
        ValueError: a non-positive voxel size or ``flush_rows``.
    """

    def __init__(self, voxel_size: float, *, with_values: bool = False, flush_rows: int = 1_000_000):
        if not (np.isfinite(voxel_size) and voxel_size > 0):
            raise ValueError(f"voxel_size {voxel_size!r}: a voxel edge must be a positive length (m)")
        if flush_rows < 1:
            raise ValueError(f"flush_rows {flush_rows!r}: must be at least 1")
        self.voxel_size = float(voxel_size)
        self.with_values = with_values
        self.flush_rows = int(flush_rows)
        self.num_points = 0  # points added (finite ones)
        self._keys = np.empty(0, dtype=np.int64)  # sorted, unique
        self._sums = np.empty((0, 3), dtype=np.float64)
        self._counts = np.empty(0, dtype=np.int64)
        self._value_sums = np.empty(0, dtype=np.float64)
        self._pending: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        self._pending_rows = 0

    def add(self, points: np.ndarray, values: np.ndarray | None = None) -> None:
        """Merge points into the grid; rows with a non-finite coordinate (or value) are dropped.

        Args:
            points: ``(N, 3)`` in the map's frame (m).
            values: ``(N,)``, given exactly when the grid was made ``with_values``.

        Raises:
            ValueError: wrong shapes, values given or missing against ``with_values``, or a point
                beyond :func:`max_coordinate`.
        """
        points = np.asarray(points, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3:
            raise ValueError(f"points must be (N, 3), got {points.shape}")
        if (values is not None) != self.with_values:
            raise ValueError("values must be given exactly when the grid is made with_values=True")
        keep = np.isfinite(points).all(axis=1)
        if values is not None:
            values = np.asarray(values, dtype=np.float64)
            if values.shape != (len(points),):
                raise ValueError(f"values must be ({len(points)},), got {values.shape}")
            keep &= np.isfinite(values)
        if not keep.all():
            points = points[keep]
            values = values[keep] if values is not None else None
        if not len(points):
            return
        keys, inverse = np.unique(self._keys_of(points), return_inverse=True)
        n = len(keys)
        sums = np.stack([np.bincount(inverse, weights=points[:, a], minlength=n) for a in range(3)], axis=1)
        counts = np.bincount(inverse, minlength=n).astype(np.int64)
        vsums = np.bincount(inverse, weights=values, minlength=n) if values is not None else np.empty(0)
        self._pending.append((keys, sums, counts, vsums))
        self._pending_rows += n
        self.num_points += len(points)
        if self._pending_rows >= max(self.flush_rows, len(self._keys) // 4):
            self.flush()

    def flush(self) -> None:
        """Merge the pending reductions into the grid (:meth:`add` does it on its own)."""
        if not self._pending:
            return
        if len(self._pending) == 1:
            keys, sums, counts, vsums = self._pending[0]
        else:
            keys, inverse = np.unique(np.concatenate([p[0] for p in self._pending]), return_inverse=True)
            n = len(keys)
            all_sums = np.concatenate([p[1] for p in self._pending])
            sums = np.stack([np.bincount(inverse, weights=all_sums[:, a], minlength=n) for a in range(3)], axis=1)
            counts = np.bincount(inverse, weights=np.concatenate([p[2] for p in self._pending]), minlength=n)
            counts = counts.astype(np.int64)  # exact: sums of integers far below 2**53
            vsums = (np.bincount(inverse, weights=np.concatenate([p[3] for p in self._pending]), minlength=n)
                     if self.with_values else np.empty(0))
        self._pending, self._pending_rows = [], 0

        pos = np.searchsorted(self._keys, keys)
        hit = pos < len(self._keys)
        hit[hit] = self._keys[pos[hit]] == keys[hit]
        at = pos[hit]  # distinct, as keys are
        self._sums[at] += sums[hit]
        self._counts[at] += counts[hit]
        if self.with_values:
            self._value_sums[at] += vsums[hit]
        new = ~hit
        if new.any():
            # keys are sorted, so new key j lands at its insertion point plus the j new keys before
            # it (what np.insert does, without its argsort of the positions)
            dest = pos[new] + np.arange(int(new.sum()))
            old = np.ones(len(self._keys) + len(dest), dtype=bool)
            old[dest] = False

            def merged(grid: np.ndarray, rows: np.ndarray) -> np.ndarray:
                out = np.empty((len(old), *grid.shape[1:]), dtype=grid.dtype)
                out[dest] = rows
                out[old] = grid
                return out

            self._keys = merged(self._keys, keys[new])
            self._sums = merged(self._sums, sums[new])
            self._counts = merged(self._counts, counts[new])
            if self.with_values:
                self._value_sums = merged(self._value_sums, vsums[new])

    def __len__(self) -> int:
        """The number of occupied voxels (pending reductions merged first)."""
        self.flush()
        return len(self._keys)

    @property
    def merged_voxels(self) -> int:
        """Occupied voxels already merged, without merging the pending ones (cheap, for progress)."""
        return len(self._keys)

    @property
    def nbytes(self) -> int:
        """Bytes held: the grid's arrays and the pending reductions."""
        grid = self._keys.nbytes + self._sums.nbytes + self._counts.nbytes + self._value_sums.nbytes
        return grid + sum(sum(a.nbytes for a in p) for p in self._pending)

    def voxels(self) -> tuple[np.ndarray, np.ndarray]:
        """``(M, 3)`` int64 voxel indices ``(i, j, k)`` in sorted order and ``(M,)`` int64 point counts."""
        self.flush()
        k = self._keys
        ijk = np.stack([(k >> (2 * KEY_BITS)) & _MASK, (k >> KEY_BITS) & _MASK, k & _MASK], axis=1) - _OFFSET
        return ijk, self._counts.copy()

    def means(self) -> tuple[np.ndarray, np.ndarray | None]:
        """Per occupied voxel, in :meth:`voxels` order: ``(M, 3)`` float64 mean of its points (m)
        and ``(M,)`` mean of its values (``None`` without values)."""
        self.flush()
        n = self._counts.astype(np.float64)
        return self._sums / n[:, None], (self._value_sums / n if self.with_values else None)

    def _keys_of(self, points: np.ndarray) -> np.ndarray:
        ijk = np.floor(points / self.voxel_size)
        if np.abs(ijk).max() >= _OFFSET - 1:
            raise ValueError(
                f"a point lies beyond {max_coordinate(self.voxel_size):.0f} m of the origin, the reach of a "
                f"{self.voxel_size:g} m voxel grid; use a larger voxel"
            )
        ijk = ijk.astype(np.int64) + _OFFSET
        return (ijk[:, 0] << (2 * KEY_BITS)) | (ijk[:, 1] << KEY_BITS) | ijk[:, 2]
