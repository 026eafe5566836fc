"""What stands along the streets: cars, street furniture, yards and buildings, block by block.

Objects are scaled, yawed copies of unit templates (:class:`Instances`); :mod:`.meshes` turns them
into triangles. Each block side is laid out in its own frame (:class:`_Edge`): ``a`` along the
sidewalk's outer line, ``b`` into the block (the street at ``b < 0``), ``z`` up from the ground.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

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

    def add(self, kind: int, *, centre, size, yaw: float, cls_name: str, refl_factor: float = 1.0) -> None:
        """Append one object: world ``centre (3,)``, own-axis ``size (3,)`` (m), ``yaw`` (rad)."""
        self.kind.append(kind)
        self.centre.append(centre)
        self.size.append(size)
        self.yaw.append(yaw)
        cid = CLASS_ID[cls_name]
        self.cls.append(cid)
        self.refl.append(BASE_REFLECTANCE[cid] * refl_factor)

    def arrays(self) -> dict[str, np.ndarray]:
        """The attributes as arrays of the shapes above."""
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

    def __init__(self, p0, u, length: float, *, street_half: float, sidewalk: float, terrain: Terrain):
        self.p0 = np.asarray(p0, dtype=np.float64)
        self.u = np.asarray(u, dtype=np.float64)
        self.n = np.array([-self.u[1], self.u[0]])
        self.length = float(length)
        self.half = float(street_half)
        self.side = float(sidewalk)
        self.yaw = math.atan2(self.u[1], self.u[0])
        self.terrain = terrain

    def xy(self, a, b):
        """World ``(2,)`` xy of edge coordinates ``a, b``."""
        return self.p0 + a * self.u + b * self.n

    def ground(self, a, b) -> float:
        """Ground height (m, world z) at edge coordinates ``a, b``."""
        p = self.xy(a, b)
        return float(self.terrain.height(p[0], p[1]))


@dataclass(frozen=True)
class Span:
    """A closed interval ``[lo, hi]`` (m) along one axis of an edge's frame."""

    lo: float
    hi: float

    @classmethod
    def around(cls, centre: float, half: float) -> Span:
        """``[centre - half, centre + half]``."""
        return cls(centre - half, centre + half)

    @property
    def mid(self) -> float:
        return 0.5 * (self.lo + self.hi)

    @property
    def length(self) -> float:
        return self.hi - self.lo


@dataclass(frozen=True)
class _Site:
    """Where objects are being placed: one block side, the list they go into, the block's stream."""

    edge: _Edge
    out: Instances
    rng: np.random.Generator

    def box(
        self,
        a: Span,
        b: Span,
        z: Span,
        cls: str,
        *,
        refl: float = 1.0,
        zref: float | None = None,
        kind: int = BOX,
        dyaw: float = 0.0,
    ) -> None:
        """Add an object spanning ``a x b x z`` in edge coordinates; heights are relative to the
        ground at its centre (or to ``zref``), ``dyaw`` (rad) turns it from the edge's direction."""
        edge = self.edge
        ac, bc = a.mid, b.mid
        g = edge.ground(ac, bc) if zref is None else zref
        p = edge.xy(ac, bc)
        self.out.add(
            kind,
            centre=(p[0], p[1], g + z.mid),
            size=(a.length, b.length, z.length),
            yaw=edge.yaw + dyaw,
            cls_name=cls,
            refl_factor=refl,
        )


@dataclass(frozen=True)
class _Lot:
    """A building plot along an edge: ``span`` in ``a``, the facade ``setback`` m into the block
    (``b``), the building ``depth`` m behind it."""

    span: Span
    setback: float
    depth: float


@dataclass(frozen=True)
class _FrontageSpec:
    """One block side to furnish: its ``edge``, the block's ``depth`` (m) behind it, and how cars
    park along it (``"road"``, ``"kerb"`` or ``"none"``)."""

    edge: _Edge
    block_depth: float
    parking: str


def _car(site: _Site, a: float, b: float) -> None:
    """A parked car (or van) centred at edge coordinates ``a, b``: body, cabin, wheels."""
    rng = site.rng
    L = rng.uniform(3.8, 4.9)
    van = rng.uniform() < 0.15
    W = 1.9 if van else rng.uniform(1.7, 1.85)
    Hb = 1.6 if van else 0.72
    refl = rng.uniform(0.4, 1.8)
    dyaw = rng.normal(0.0, 0.02)
    g = site.edge.ground(a, b)
    ca, sa = math.cos(dyaw), math.sin(dyaw)

    def part(*, at: tuple[float, float], size: tuple[float, float], z: Span, refl: float = refl) -> None:
        """A part at offset ``at`` (along, across the car) from its centre, ``size`` its footprint."""
        (da, db), (length, width) = at, size
        ra, rb = da * ca - db * sa, da * sa + db * ca
        site.box(
            Span.around(a + ra, length / 2), Span.around(b + rb, width / 2), z, "car", refl=refl, zref=g, dyaw=dyaw
        )

    part(at=(0.0, 0.0), size=(L, W), z=Span(0.3, 0.3 + Hb))
    if not van:
        back = rng.choice([-1.0, 1.0]) * 0.06 * L
        part(
            at=(back, 0.0),
            size=(0.55 * L, W - 0.2),
            z=Span(0.3 + Hb, 0.3 + Hb + rng.uniform(0.45, 0.6)),
            refl=refl * 0.5,
        )
    for da in (-0.33 * L, 0.33 * L):
        for db in (-0.5 * W + 0.12, 0.5 * W - 0.12):
            part(at=(da, db), size=(0.64, 0.22), z=Span(0.0, 0.64), refl=0.5)


def _building(site: _Site, lot: _Lot) -> None:
    """A building whose facade lies at ``b = lot.setback``: body, glass, piers, spandrels, door, balconies."""
    rng, box = site.rng, site.box
    a0, a1, f, depth = lot.span.lo, lot.span.hi, lot.setback, lot.depth
    floors = int(rng.integers(2, 8))
    fh = rng.uniform(2.9, 3.6)
    H = floors * fh + rng.uniform(0.3, 1.5)
    g = site.edge.ground(lot.span.mid, f)
    refl = rng.uniform(0.6, 1.5)
    rec = rng.uniform(0.15, 0.35)  # window recess
    box(lot.span, Span(f + rec, f + depth), Span(-1.5, H), "building", refl=refl, zref=g)
    w = lot.span.length
    n_bays = max(int(w // rng.uniform(2.6, 4.0)), 1)
    bay = w / n_bays
    win_w = min(rng.uniform(1.0, 1.8), bay - 0.5)
    sill, win_h = rng.uniform(0.8, 1.0), rng.uniform(1.2, 1.7)
    if win_w < 0.4:
        return
    box(lot.span, Span(f + rec - 0.04, f + rec - 0.02), Span(0.5, H - 0.3), "glass", zref=g)
    facade = Span(f, f + rec)
    pier = bay - win_w
    for k in range(n_bays + 1):
        c = a0 + k * bay
        box(Span(max(c - pier / 2, a0), min(c + pier / 2, a1)), facade, Span(-1.5, H), "building", refl=refl, zref=g)
    door = int(rng.integers(0, n_bays))
    for k in range(floors + 1):
        z0 = -1.5 if k == 0 else (k - 1) * fh + sill + win_h
        z1 = H if k == floors else k * fh + sill
        if k == 0:
            d0, d1 = a0 + door * bay, a0 + (door + 1) * bay
            box(Span(a0, d0), facade, Span(z0, z1), "building", refl=refl, zref=g)
            box(Span(d1, a1), facade, Span(z0, z1), "building", refl=refl, zref=g)  # door: ground to window head
        else:
            box(lot.span, facade, Span(z0, z1), "building", refl=refl, zref=g)
    if floors >= 3 and rng.uniform() < 0.35 and f > 1.6:
        for k in range(1, floors):
            for bidx in range(n_bays):
                if rng.uniform() < 0.5:
                    c0 = a0 + bidx * bay + 0.2
                    along = Span(c0, c0 + bay - 0.4)
                    box(along, Span(f - 1.2, f), Span(k * fh - 0.05, k * fh + 0.12), "building", refl=refl, zref=g)
                    box(along, Span(f - 1.2, f - 1.15), Span(k * fh + 0.12, k * fh + 1.0), "fence", zref=g)


def _tree(site: _Site, a: float, b: float) -> None:
    """A tree at edge coordinates ``a, b``: an octagonal trunk under a spherical crown."""
    rng = site.rng
    g = site.edge.ground(a, b)
    trunk_h = rng.uniform(1.8, 3.5)
    r = rng.uniform(0.12, 0.25)
    site.box(Span.around(a, r), Span.around(b, r), Span(-0.2, trunk_h + 0.5), "trunk", zref=g, kind=CYLINDER)
    cr = rng.uniform(1.5, 3.5)
    ch = cr * rng.uniform(1.0, 1.6)
    crown = Span(trunk_h, trunk_h + 2 * ch * 0.9)
    site.box(
        Span.around(a, cr), Span.around(b, cr), crown, "vegetation", refl=rng.uniform(0.8, 1.2), zref=g, kind=SPHERE
    )


def _frontage(site: _Site, spec: _FrontageSpec) -> None:
    """Everything along one block side: parked cars, street furniture, yards and buildings."""
    rng, edge, box = site.rng, site.edge, site.box
    L = edge.length
    kerb = -edge.side
    # Parked cars, in the road along the kerb or half on the sidewalk.
    if spec.parking != "none":
        occ = rng.uniform(0.0, 0.85)
        b = kerb - 0.95 if spec.parking == "road" else kerb + 0.2
        a = rng.uniform(6.0, 12.0)
        while a < L - 12.0:
            if rng.uniform() < occ:
                _car(site, a + 2.4, b)
                a += 4.9 + rng.uniform(0.5, 2.5)
            else:
                a += rng.uniform(3.0, 12.0)
    # Street lights and signs near the kerb; avenue trees on some streets.
    a = rng.uniform(3.0, 20.0)
    spacing = rng.uniform(22.0, 40.0)
    while a < L - 3.0:
        g = edge.ground(a, kerb + 0.5)
        box(
            Span.around(a, 0.1),
            Span(kerb + 0.4, kerb + 0.6),
            Span(0.0, rng.uniform(5.5, 9.0)),
            "pole",
            zref=g + 0.15,
            kind=CYLINDER,
        )
        a += spacing
    for _ in range(int(rng.integers(0, 3))):
        a = rng.uniform(2.0, L - 2.0)
        g = edge.ground(a, kerb + 0.4)
        box(Span.around(a, 0.04), Span(kerb + 0.36, kerb + 0.44), Span(0.0, 2.6), "pole", zref=g + 0.15, kind=CYLINDER)
        box(Span.around(a, 0.3), Span(kerb + 0.3, kerb + 0.33), Span(2.0, 2.6), "sign", zref=g + 0.15)
    if rng.uniform() < 0.4 and edge.side > 2.5:
        a = rng.uniform(4.0, 12.0)
        step = rng.uniform(8.0, 15.0)
        while a < L - 4.0:
            _tree(site, a, kerb + 1.0)
            a += step * rng.uniform(0.8, 1.2)

    kind = rng.choice(["buildings", "park", "wall"], p=[0.75, 0.15, 0.10])
    max_depth = max(spec.block_depth / 2.0 - 1.0, 6.0)
    if kind == "buildings":
        a = rng.uniform(2.0, 6.0)
        while a < L - 10.0:
            w = min(rng.uniform(8.0, 30.0), L - 2.0 - a)
            f = rng.uniform(1.0, 11.0)
            f = min(f, max_depth - 6.0)
            lot = _Lot(Span(a, a + w), setback=f, depth=min(rng.uniform(8.0, 18.0), max_depth - f))
            _building(site, lot)
            if f > 1.5:
                _yard(site, lot)
            a += w + (rng.uniform(1.0, 8.0) if rng.uniform() < 0.35 else 0.0)
    elif kind == "park":
        a0, a1 = 0.5, L - 0.5
        box(Span(a0, a1), Span(0.2, 0.25), Span(0.0, rng.uniform(1.0, 1.8)), "fence")
        for _ in range(int(L * min(max_depth, 30.0) / 120.0)):
            _tree(site, rng.uniform(a0 + 2, a1 - 2), rng.uniform(2.0, min(max_depth, 30.0)))
        for _ in range(int(L / 15.0)):
            a = rng.uniform(a0 + 1, a1 - 1)
            r = rng.uniform(0.6, 1.5)
            box(Span.around(a, r), Span(1.0, 1.0 + 2 * r), Span(-0.2, rng.uniform(0.6, 1.6)), "vegetation", kind=SPHERE)
    else:
        box(Span(0.5, L - 0.5), Span(0.2, 0.5), Span(-0.5, rng.uniform(1.8, 3.0)), "wall", refl=rng.uniform(0.7, 1.3))
        f = rng.uniform(6.0, 14.0)
        if max_depth > f + 8:
            _building(site, _Lot(Span(5.0, L - 5.0), setback=f, depth=min(15.0, max_depth - f)))


def _yard(site: _Site, lot: _Lot) -> None:
    """Front yard of a building set back by ``lot.setback``: a wall, fence or hedge on the line, bushes."""
    rng, box = site.rng, site.box
    a0, a1, f = lot.span.lo, lot.span.hi, lot.setback
    u = rng.uniform()
    if u < 0.25:
        box(lot.span, Span(0.1, 0.35), Span(-0.3, rng.uniform(0.5, 1.2)), "wall", refl=rng.uniform(0.7, 1.3))
    elif u < 0.5:
        box(lot.span, Span(0.15, 0.2), Span(0.0, rng.uniform(1.0, 1.8)), "fence")
    elif u < 0.65:
        box(lot.span, Span(0.1, 0.9), Span(-0.2, rng.uniform(0.9, 1.6)), "vegetation")
    for _ in range(int(rng.integers(0, 4))):
        if f < 2.5:
            break
        a = rng.uniform(a0 + 1, a1 - 1)
        r = rng.uniform(0.4, max(min(1.2, (f - 1.0) / 2), 0.41))
        b = rng.uniform(0.6 + r, max(f - r - 0.3, 0.61 + r))
        box(Span.around(a, r), Span.around(b, r), Span(-0.2, rng.uniform(0.5, 1.5)), "vegetation", kind=SPHERE)
    if f > 5.0 and rng.uniform() < 0.3:
        _tree(site, rng.uniform(a0 + 2, a1 - 2), rng.uniform(2.5, f - 2.0))


def _parking_mode(grid: StreetGrid, axis: int, k: int) -> str:
    """How cars park along street ``k`` of ``axis``: in the road, half on the kerb, or not at all."""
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
    """The objects of each block ``(i, j)`` (between avenues i, i+1 and streets j, j+1), world frame.

    Each block draws from its own ``SeedSequence`` child keyed by ``(i, j)``, so a block looks the
    same whichever stretch of route builds it.
    """

    def side(p0, u, length: float, *, axis: int, k: int, depth: float) -> _FrontageSpec:
        """The block side from corner ``p0`` along ``u`` by street ``k`` of ``axis`` (0: an avenue)."""
        half, walk = (grid.x_half[k], grid.x_side[k]) if axis == 0 else (grid.y_half[k], grid.y_side[k])
        edge = _Edge(p0, u, length, street_half=half, sidewalk=walk, terrain=terrain)
        return _FrontageSpec(edge, block_depth=depth, parking=_parking_mode(grid, axis, k))

    out = Instances()
    for i, j in blocks:
        rng = np.random.default_rng(np.random.SeedSequence(seed_seq.entropy, spawn_key=seed_seq.spawn_key + (3, i, j)))
        x0 = grid.xs[i] + grid.x_half[i] + grid.x_side[i]
        x1 = grid.xs[i + 1] - grid.x_half[i + 1] - grid.x_side[i + 1]
        y0 = grid.ys[j] + grid.y_half[j] + grid.y_side[j]
        y1 = grid.ys[j + 1] - grid.y_half[j + 1] - grid.y_side[j + 1]
        w, h = x1 - x0, y1 - y0
        sides = [
            side((x0, y0), (1, 0), w, axis=1, k=j, depth=h),
            side((x1, y0), (0, 1), h, axis=0, k=i + 1, depth=w),
            side((x1, y1), (-1, 0), w, axis=1, k=j + 1, depth=h),
            side((x0, y1), (0, -1), h, axis=0, k=i, depth=w),
        ]
        for spec in sides:
            _frontage(_Site(spec.edge, out, rng), spec)
    return out
