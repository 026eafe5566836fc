"""What stands along the streets: cars, street furniture, yards and buildings, block by block."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from hapose.datasets.sim.streets import StreetGrid, Terrain
from hapose.datasets.sim.surfaces import BASE_REFLECTANCE, CLASS_ID

BOX, SPHERE, CYLINDER = 0, 1, 2


@dataclass
class Instances:
    """Scene objects as scaled, yawed copies of unit templates (box, sphere, cylinder).

    Attributes:
        kind: ``(N,)`` template id (``BOX``, ``SPHERE``, ``CYLINDER``).
        centre: ``(N, 3)`` world position of the template's centre (m).
        size: ``(N, 3)`` extents along the object's own x, y, z (m).
        yaw: ``(N,)`` rotation about world z (rad).
        cls: ``(N,)`` surface class id (``CLASS_ID``).
        refl: ``(N,)`` base reflectance of this object (class value times a per-object factor).
    """

    kind: list = field(default_factory=list)
    centre: list = field(default_factory=list)
    size: list = field(default_factory=list)
    yaw: list = field(default_factory=list)
    cls: list = field(default_factory=list)
    refl: list = field(default_factory=list)

    def add(self, kind, centre, size, yaw, cls_name, refl_factor=1.0) -> None:
        self.kind.append(kind)
        self.centre.append(centre)
        self.size.append(size)
        self.yaw.append(yaw)
        cid = CLASS_ID[cls_name]
        self.cls.append(cid)
        self.refl.append(BASE_REFLECTANCE[cid] * refl_factor)

    def arrays(self) -> dict[str, np.ndarray]:
        n = len(self.kind)
        return {
            "kind": np.asarray(self.kind, dtype=np.int8).reshape(n),
            "centre": np.asarray(self.centre, dtype=np.float64).reshape(n, 3),
            "size": np.asarray(self.size, dtype=np.float64).reshape(n, 3),
            "yaw": np.asarray(self.yaw, dtype=np.float64).reshape(n),
            "cls": np.asarray(self.cls, dtype=np.int16).reshape(n),
            "refl": np.asarray(self.refl, dtype=np.float64).reshape(n),
        }


class _Edge:
    """One side of a block, walked counter-clockwise: local ``a`` along the sidewalk's outer line,
    ``b`` into the block (street at ``b < 0``), ``z`` up from the ground."""

    def __init__(self, p0, u, length, street_half, sidewalk, terrain: Terrain):
        self.p0 = np.asarray(p0, dtype=np.float64)
        self.u = np.asarray(u, dtype=np.float64)
        self.n = np.array([-self.u[1], self.u[0]])
        self.length = float(length)
        self.half = float(street_half)
        self.side = float(sidewalk)
        self.yaw = math.atan2(self.u[1], self.u[0])
        self.terrain = terrain

    def xy(self, a, b):
        return self.p0 + a * self.u + b * self.n

    def ground(self, a, b):
        p = self.xy(a, b)
        return float(self.terrain.height(p[0], p[1]))

    def box(self, out: Instances, a0, a1, b0, b1, z0, z1, cls, refl=1.0, zref=None, kind=BOX, dyaw=0.0):
        """Add an object spanning ``[a0, a1] x [b0, b1] x [z0, z1]`` in edge coordinates; heights are
        relative to the ground at its centre (or to ``zref``)."""
        ac, bc = 0.5 * (a0 + a1), 0.5 * (b0 + b1)
        g = self.ground(ac, bc) if zref is None else zref
        p = self.xy(ac, bc)
        out.add(kind, (p[0], p[1], g + 0.5 * (z0 + z1)), (a1 - a0, b1 - b0, z1 - z0), self.yaw + dyaw, cls, refl)


def _car(edge: _Edge, out: Instances, rng, a, b) -> None:
    L = rng.uniform(3.8, 4.9)
    van = rng.uniform() < 0.15
    W = 1.9 if van else rng.uniform(1.7, 1.85)
    Hb = 1.6 if van else 0.72
    refl = rng.uniform(0.4, 1.8)
    dyaw = rng.normal(0.0, 0.02)
    g = edge.ground(a, b)
    ca, sa = math.cos(dyaw), math.sin(dyaw)

    def part(da, db, l, w, z0, z1, cls="car", r=refl):
        ra, rb = da * ca - db * sa, da * sa + db * ca
        edge.box(out, a + ra - l / 2, a + ra + l / 2, b + rb - w / 2, b + rb + w / 2, z0, z1, cls, r, zref=g, dyaw=dyaw)

    part(0.0, 0.0, L, W, 0.3, 0.3 + Hb)
    if not van:
        back = rng.choice([-1.0, 1.0]) * 0.06 * L
        part(back, 0.0, 0.55 * L, W - 0.2, 0.3 + Hb, 0.3 + Hb + rng.uniform(0.45, 0.6), "car", refl * 0.5)
    for da in (-0.33 * L, 0.33 * L):
        for db in (-0.5 * W + 0.12, 0.5 * W - 0.12):
            part(da, db, 0.64, 0.22, 0.0, 0.64, "car", 0.5)


def _building(edge: _Edge, out: Instances, rng, a0, a1, f, depth) -> None:
    """A building whose facade lies at ``b = f``: body, glass, piers, spandrels, door, balconies."""
    floors = int(rng.integers(2, 8))
    fh = rng.uniform(2.9, 3.6)
    H = floors * fh + rng.uniform(0.3, 1.5)
    g = edge.ground(0.5 * (a0 + a1), f)
    refl = rng.uniform(0.6, 1.5)
    rec = rng.uniform(0.15, 0.35)  # window recess
    edge.box(out, a0, a1, f + rec, f + depth, -1.5, H, "building", refl, zref=g)
    w = a1 - a0
    n_bays = max(int(w // rng.uniform(2.6, 4.0)), 1)
    bay = w / n_bays
    win_w = min(rng.uniform(1.0, 1.8), bay - 0.5)
    sill, win_h = rng.uniform(0.8, 1.0), rng.uniform(1.2, 1.7)
    if win_w < 0.4:
        return
    edge.box(out, a0, a1, f + rec - 0.04, f + rec - 0.02, 0.5, H - 0.3, "glass", 1.0, zref=g)
    pier = bay - win_w
    for k in range(n_bays + 1):
        c = a0 + k * bay
        lo, hi = max(c - pier / 2, a0), min(c + pier / 2, a1)
        edge.box(out, lo, hi, f, f + rec, -1.5, H, "building", refl, zref=g)
    door = int(rng.integers(0, n_bays))
    for k in range(floors + 1):
        z0 = -1.5 if k == 0 else (k - 1) * fh + sill + win_h
        z1 = H if k == floors else k * fh + sill
        if k == 0:
            d0, d1 = a0 + door * bay, a0 + (door + 1) * bay
            edge.box(out, a0, d0, f, f + rec, z0, z1, "building", refl, zref=g)
            edge.box(out, d1, a1, f, f + rec, z0, z1, "building", refl, zref=g)  # door: ground to window head
        else:
            edge.box(out, a0, a1, f, f + rec, z0, z1, "building", refl, zref=g)
    if floors >= 3 and rng.uniform() < 0.35 and f > 1.6:
        for k in range(1, floors):
            for bidx in range(n_bays):
                if rng.uniform() < 0.5:
                    c0 = a0 + bidx * bay + 0.2
                    edge.box(out, c0, c0 + bay - 0.4, f - 1.2, f, k * fh - 0.05, k * fh + 0.12, "building", refl, zref=g)
                    edge.box(out, c0, c0 + bay - 0.4, f - 1.2, f - 1.15, k * fh + 0.12, k * fh + 1.0, "fence", 1.0, zref=g)


def _tree(edge: _Edge, out: Instances, rng, a, b) -> None:
    g = edge.ground(a, b)
    trunk_h = rng.uniform(1.8, 3.5)
    r = rng.uniform(0.12, 0.25)
    edge.box(out, a - r, a + r, b - r, b + r, -0.2, trunk_h + 0.5, "trunk", 1.0, zref=g, kind=CYLINDER)
    cr = rng.uniform(1.5, 3.5)
    ch = cr * rng.uniform(1.0, 1.6)
    edge.box(out, a - cr, a + cr, b - cr, b + cr, trunk_h, trunk_h + 2 * ch * 0.9, "vegetation", rng.uniform(0.8, 1.2), zref=g, kind=SPHERE)


def _frontage(edge: _Edge, out: Instances, rng, block_depth: float, parking: str) -> None:
    """Everything along one block side: parked cars, street furniture, yards and buildings."""
    L = edge.length
    kerb = -edge.side
    # Parked cars, in the road along the kerb or half on the sidewalk.
    if parking != "none":
        occ = rng.uniform(0.0, 0.85)
        b = kerb - 0.95 if parking == "road" else kerb + 0.2
        a = rng.uniform(6.0, 12.0)
        while a < L - 12.0:
            if rng.uniform() < occ:
                _car(edge, out, rng, a + 2.4, b)
                a += 4.9 + rng.uniform(0.5, 2.5)
            else:
                a += rng.uniform(3.0, 12.0)
    # Street lights and signs near the kerb; avenue trees on some streets.
    a = rng.uniform(3.0, 20.0)
    spacing = rng.uniform(22.0, 40.0)
    while a < L - 3.0:
        g = edge.ground(a, kerb + 0.5)
        edge.box(out, a - 0.1, a + 0.1, kerb + 0.4, kerb + 0.6, 0.0, rng.uniform(5.5, 9.0), "pole", 1.0, zref=g + 0.15, kind=CYLINDER)
        a += spacing
    for _ in range(int(rng.integers(0, 3))):
        a = rng.uniform(2.0, L - 2.0)
        g = edge.ground(a, kerb + 0.4)
        edge.box(out, a - 0.04, a + 0.04, kerb + 0.36, kerb + 0.44, 0.0, 2.6, "pole", 1.0, zref=g + 0.15, kind=CYLINDER)
        edge.box(out, a - 0.3, a + 0.3, kerb + 0.3, kerb + 0.33, 2.0, 2.6, "sign", 1.0, zref=g + 0.15)
    if rng.uniform() < 0.4 and edge.side > 2.5:
        a = rng.uniform(4.0, 12.0)
        step = rng.uniform(8.0, 15.0)
        while a < L - 4.0:
            _tree(edge, out, rng, a, kerb + 1.0)
            a += step * rng.uniform(0.8, 1.2)

    kind = rng.choice(["buildings", "park", "wall"], p=[0.75, 0.15, 0.10])
    max_depth = max(block_depth / 2.0 - 1.0, 6.0)
    if kind == "buildings":
        a = rng.uniform(2.0, 6.0)
        while a < L - 10.0:
            w = min(rng.uniform(8.0, 30.0), L - 2.0 - a)
            f = rng.uniform(1.0, 11.0)
            f = min(f, max_depth - 6.0)
            depth = min(rng.uniform(8.0, 18.0), max_depth - f)
            _building(edge, out, rng, a, a + w, f, depth)
            if f > 1.5:
                _yard(edge, out, rng, a, a + w, f)
            a += w + (rng.uniform(1.0, 8.0) if rng.uniform() < 0.35 else 0.0)
    elif kind == "park":
        a0, a1 = 0.5, L - 0.5
        edge.box(out, a0, a1, 0.2, 0.25, 0.0, rng.uniform(1.0, 1.8), "fence", 1.0)
        for _ in range(int(L * min(max_depth, 30.0) / 120.0)):
            _tree(edge, out, rng, rng.uniform(a0 + 2, a1 - 2), rng.uniform(2.0, min(max_depth, 30.0)))
        for _ in range(int(L / 15.0)):
            a = rng.uniform(a0 + 1, a1 - 1)
            r = rng.uniform(0.6, 1.5)
            edge.box(out, a - r, a + r, 1.0, 1.0 + 2 * r, -0.2, rng.uniform(0.6, 1.6), "vegetation", 1.0, kind=SPHERE)
    else:
        edge.box(out, 0.5, L - 0.5, 0.2, 0.5, -0.5, rng.uniform(1.8, 3.0), "wall", rng.uniform(0.7, 1.3))
        f = rng.uniform(6.0, 14.0)
        if max_depth > f + 8:
            _building(edge, out, rng, 5.0, L - 5.0, f, min(15.0, max_depth - f))


def _yard(edge: _Edge, out: Instances, rng, a0, a1, f) -> None:
    """Front yard of a building set back by ``f``: a wall, fence or hedge on the line, bushes."""
    u = rng.uniform()
    if u < 0.25:
        edge.box(out, a0, a1, 0.1, 0.35, -0.3, rng.uniform(0.5, 1.2), "wall", rng.uniform(0.7, 1.3))
    elif u < 0.5:
        edge.box(out, a0, a1, 0.15, 0.2, 0.0, rng.uniform(1.0, 1.8), "fence", 1.0)
    elif u < 0.65:
        edge.box(out, a0, a1, 0.1, 0.9, -0.2, rng.uniform(0.9, 1.6), "vegetation", 1.0)
    for _ in range(int(rng.integers(0, 4))):
        if f < 2.5:
            break
        a = rng.uniform(a0 + 1, a1 - 1)
        r = rng.uniform(0.4, max(min(1.2, (f - 1.0) / 2), 0.41))
        b = rng.uniform(0.6 + r, max(f - r - 0.3, 0.61 + r))
        edge.box(out, a - r, a + r, b - r, b + r, -0.2, rng.uniform(0.5, 1.5), "vegetation", 1.0, kind=SPHERE)
    if f > 5.0 and rng.uniform() < 0.3:
        _tree(edge, out, rng, rng.uniform(a0 + 2, a1 - 2), rng.uniform(2.5, f - 2.0))


def _parking_mode(grid: StreetGrid, axis: int, k: int) -> str:
    half = (grid.x_half if axis == 0 else grid.y_half)[k]
    lane = grid.lane_offset(axis, k)
    if half - 1.85 >= lane + 1.3:
        return "road"
    if half - 1.1 >= lane + 1.3:
        return "kerb"
    return "none"


def populate_blocks(
    grid: StreetGrid, terrain: Terrain, blocks: Sequence[tuple[int, int]], seed_seq: np.random.SeedSequence
) -> Instances:
    """The objects of each block ``(i, j)`` (between avenues i, i+1 and streets j, j+1).

    Each block draws from its own ``SeedSequence`` child keyed by ``(i, j)``, so a block looks the
    same whichever stretch of route builds it.
    """
    out = Instances()
    for i, j in blocks:
        rng = np.random.default_rng(np.random.SeedSequence(seed_seq.entropy, spawn_key=seed_seq.spawn_key + (3, i, j)))
        x0 = grid.xs[i] + grid.x_half[i] + grid.x_side[i]
        x1 = grid.xs[i + 1] - grid.x_half[i + 1] - grid.x_side[i + 1]
        y0 = grid.ys[j] + grid.y_half[j] + grid.y_side[j]
        y1 = grid.ys[j + 1] - grid.y_half[j + 1] - grid.y_side[j + 1]
        w, h = x1 - x0, y1 - y0
        edges = [
            (_Edge((x0, y0), (1, 0), w, grid.y_half[j], grid.y_side[j], terrain), h, _parking_mode(grid, 1, j)),
            (_Edge((x1, y0), (0, 1), h, grid.x_half[i + 1], grid.x_side[i + 1], terrain), w, _parking_mode(grid, 0, i + 1)),
            (_Edge((x1, y1), (-1, 0), w, grid.y_half[j + 1], grid.y_side[j + 1], terrain), h, _parking_mode(grid, 1, j + 1)),
            (_Edge((x0, y1), (0, -1), h, grid.x_half[i], grid.x_side[i], terrain), w, _parking_mode(grid, 0, i)),
        ]
        for edge, depth, parking in edges:
            _frontage(edge, out, rng, depth, parking)
    return out
