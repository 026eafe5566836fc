"""The street network and the rolling ground it lies on (world frame: z up, x east, metres)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Unit steps of the four headings a car drives on the grid, E, N, W, S (heading ``k + 1`` is a
#: left turn from heading ``k``): heading ``k`` takes junction ``(i, j)`` to ``(i, j) + HEADINGS[k]``.
HEADINGS: tuple[tuple[int, int], ...] = ((1, 0), (0, 1), (-1, 0), (0, -1))


@dataclass(frozen=True)
class StreetGrid:
    """A grid of straight streets.

    ``xs[i]`` is the centre line of the i-th street running along y ("avenue"), ``ys[j]`` of the
    j-th street running along x. Junction ``(i, j)`` lies at ``(xs[i], ys[j])``. Widths are kerb
    to kerb (``2 * half``); sidewalks lie outside the kerbs.

    Attributes:
        xs, x_half, x_side: ``(I,)`` avenue centres, road half widths, sidewalk widths (m).
        ys, y_half, y_side: ``(J,)`` the same for the streets along x.
        origin: ``(i0, j0)``, the junction nearest the world origin.
    """

    xs: np.ndarray
    x_half: np.ndarray
    x_side: np.ndarray
    ys: np.ndarray
    y_half: np.ndarray
    y_side: np.ndarray
    origin: tuple[int, int]

    def lane_offset(self, axis: int, k: int) -> float:
        """Distance (m) of the driving lane's centre line right of street ``k``'s centre line."""
        half = (self.x_half if axis == 0 else self.y_half)[k]
        return float(np.clip(half / 2.0, 1.5, 2.2))


def make_street_grid(rng: np.random.Generator, reach: float) -> StreetGrid:
    """Streets covering ``[-reach, reach]^2`` (m) around the origin.

    Blocks are 70-160 m; roads 7-10.5 m kerb to kerb; sidewalks 2-4 m.
    """

    def axis(n_side: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        gaps = rng.uniform(70.0, 160.0, size=2 * n_side)
        pos = np.concatenate([[0.0], np.cumsum(gaps[:n_side])])
        neg = -np.cumsum(gaps[n_side:])[::-1]
        centres = np.concatenate([neg, pos]) + rng.uniform(-30.0, 30.0)
        half = rng.uniform(3.5, 5.25, size=centres.size)
        side = rng.uniform(2.0, 4.0, size=centres.size)
        return centres, half, side, n_side

    n = int(math.ceil(reach / 70.0)) + 2
    xs, xh, xw, i0 = axis(n)
    ys, yh, yw, j0 = axis(n)
    return StreetGrid(xs, xh, xw, ys, yh, yw, (i0, j0))


@dataclass(frozen=True)
class Terrain:
    """Gently rolling ground: ``z = sum_k A_k sin(2 pi (c_k . xy) / L_k + phi_k)``, slopes <= 4.5 %."""

    amplitude: np.ndarray  # (K,) m
    direction: np.ndarray  # (K, 2) unit
    wavelength: np.ndarray  # (K,) m
    phase: np.ndarray  # (K,) rad

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Ground height (m) at world ``x, y`` (any equal shapes)."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        z = np.zeros(np.broadcast_shapes(x.shape, y.shape))
        for A, c, L, p in zip(self.amplitude, self.direction, self.wavelength, self.phase):
            z = z + A * np.sin(2.0 * np.pi * (c[0] * x + c[1] * y) / L + p)
        return z


def make_terrain(rng: np.random.Generator, max_slope: float = 0.045) -> Terrain:
    """Three random ground undulations of 250-900 m wavelength, scaled to ``max_slope``."""
    k = 3
    A = rng.uniform(0.5, 3.0, size=k)
    L = rng.uniform(250.0, 900.0, size=k)
    ang = rng.uniform(0.0, 2.0 * np.pi, size=k)
    bound = float(np.sum(2.0 * np.pi * A / L))
    A = A * min(1.0, max_slope / bound) * rng.uniform(0.3, 1.0)
    return Terrain(A, np.stack([np.cos(ang), np.sin(ang)], axis=1), L, rng.uniform(0, 2 * np.pi, size=k))
