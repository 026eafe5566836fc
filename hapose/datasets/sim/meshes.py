"""Triangle meshes of the scene: the ground as a height field, the objects from unit templates.

Mesh vertices are in a local frame: world minus the mesh's ``origin``, so that float32 ray
casting keeps centimetres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hapose.datasets.sim.scene import BOX, CYLINDER, SPHERE, populate_blocks
from hapose.datasets.sim.streets import StreetGrid, Terrain
from hapose.datasets.sim.surfaces import BASE_REFLECTANCE, CLASS_ID

BBox = tuple[float, float, float, float]
"""``(xmin, xmax, ymin, ymax)`` world metres."""


def _templates() -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Unit templates centred on the origin with extents 1 along each axis."""
    box_v = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
    box_f = np.array(
        [[0, 2, 3], [0, 3, 1], [4, 5, 7], [4, 7, 6], [0, 1, 5], [0, 5, 4],
         [2, 6, 7], [2, 7, 3], [0, 4, 6], [0, 6, 2], [1, 3, 7], [1, 7, 5]]
    )
    # Icosphere, one subdivision (80 faces).
    t = (1 + 5**0.5) / 2
    v = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
                  [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], dtype=np.float64)
    f = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6],
         [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10],
         [8, 6, 7], [9, 8, 1]]
    verts = list(v / np.linalg.norm(v, axis=1, keepdims=True))
    mid = {}

    def midpoint(a, b):
        key = (min(a, b), max(a, b))
        if key not in mid:
            m = verts[a] + verts[b]
            verts.append(m / np.linalg.norm(m))
            mid[key] = len(verts) - 1
        return mid[key]

    faces = []
    for a, b, c in f:
        ab, bc, ca = midpoint(a, b), midpoint(b, c), midpoint(c, a)
        faces += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
    sph_v, sph_f = np.array(verts) * 0.5, np.array(faces)
    # Octagonal prism.
    ang = np.arange(8) * np.pi / 4
    ring = np.stack([0.5 * np.cos(ang), 0.5 * np.sin(ang)], axis=1)
    cyl_v = np.concatenate([np.c_[ring, np.full(8, -0.5)], np.c_[ring, np.full(8, 0.5)], [[0, 0, -0.5], [0, 0, 0.5]]])
    cyl_f = []
    for k in range(8):
        n = (k + 1) % 8
        cyl_f += [[k, n, 8 + n], [k, 8 + n, 8 + k], [16, n, k], [17, 8 + k, 8 + n]]
    return {BOX: (box_v, box_f), SPHERE: (sph_v, sph_f), CYLINDER: (cyl_v, np.array(cyl_f))}


_TEMPLATES = _templates()


@dataclass(frozen=True)
class Mesh:
    """A triangle soup with a surface class and base reflectance per triangle.

    Attributes:
        vertices: ``(V, 3)`` float64, world frame minus ``origin``.
        triangles: ``(T, 3)`` int64 vertex indices.
        cls: ``(T,)`` int16 class ids.
        refl: ``(T,)`` float64 base reflectance.
        origin: ``(3,)`` world position of the mesh frame's origin (keeps float32 coordinates small).
    """

    vertices: np.ndarray
    triangles: np.ndarray
    cls: np.ndarray
    refl: np.ndarray
    origin: np.ndarray


def instances_mesh(inst: dict[str, np.ndarray], origin: np.ndarray) -> Mesh:
    """Instantiate the templates: ``(N,)`` objects (``Instances.arrays()``) -> one :class:`Mesh` in
    the frame at world ``origin (3,)``."""
    Vs, Fs, Cs, Rs = [], [], [], []
    offset = 0
    for kind, (tv, tf) in _TEMPLATES.items():
        sel = inst["kind"] == kind
        n = int(sel.sum())
        if not n:
            continue
        size, yaw = inst["size"][sel], inst["yaw"][sel]
        c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
        local = tv[None] * size[:, None, :]
        world = np.empty_like(local)
        world[..., 0] = c * local[..., 0] - s * local[..., 1]
        world[..., 1] = s * local[..., 0] + c * local[..., 1]
        world[..., 2] = local[..., 2]
        world += (inst["centre"][sel] - origin)[:, None, :]
        Vs.append(world.reshape(-1, 3))
        Fs.append((tf[None] + (offset + np.arange(n) * len(tv))[:, None, None]).reshape(-1, 3))
        Cs.append(np.repeat(inst["cls"][sel], len(tf)))
        Rs.append(np.repeat(inst["refl"][sel], len(tf)))
        offset += n * len(tv)
    if not Vs:
        return Mesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros(0, np.int16), np.zeros(0), origin)
    return Mesh(np.concatenate(Vs), np.concatenate(Fs), np.concatenate(Cs), np.concatenate(Rs), origin)


def ground_mesh(
    grid: StreetGrid, terrain: Terrain, bbox: BBox, origin: np.ndarray, *, spacing: float = 4.0, aligned: bool = False
) -> Mesh:
    """Road, kerbs, sidewalks and the ground between, as a height field over ``bbox``.

    A rectilinear grid whose lines include every kerb (doubled 2 cm apart, so the 15 cm kerb step
    is a near-vertical face) and every sidewalk edge; z follows the terrain, raised by the kerb
    height off the road.

    Args:
        bbox: ``(xmin, xmax, ymin, ymax)`` world metres.
        origin: ``(3,)`` world position of the mesh frame's origin.
        spacing: grid line spacing (m) away from the streets' edges.
        aligned: lay those lines at whole multiples of ``spacing`` (world frame), not from
            ``bbox``'s corner, so that two stretches over one place get the same triangles (the
            height field is linear between lines: up to ~3 mm off the terrain, differently for
            lines laid differently).
    """
    kerb_h, eps = 0.15, 0.02
    xmin, xmax, ymin, ymax = bbox

    def lines(lo, hi, centres, half, side):
        start = math.floor(lo / spacing) * spacing if aligned else lo
        base = np.arange(start, hi + spacing, spacing)
        sel = (centres + half + side >= lo - 1) & (centres - half - side <= hi + 1)
        c, h, w = centres[sel], half[sel], side[sel]
        extra = np.concatenate([c - h, c + h, c - h - eps, c + h + eps, c - h - w, c + h + w])
        v = np.unique(np.concatenate([base, extra[(extra >= lo) & (extra <= hi)]]))
        return v, (c, h, w)

    gx, sx = lines(xmin, xmax, grid.xs, grid.x_half, grid.x_side)
    gy, sy = lines(ymin, ymax, grid.ys, grid.y_half, grid.y_side)

    def band(coord, streets):
        """0 road, 1 kerb face, 2 sidewalk, 3 off-street, from the distance to the nearest street."""
        c, h, w = streets
        code = np.full(coord.shape, 3, dtype=np.int8)
        for ci, hi, wi in zip(c, h, w):
            d = np.abs(coord - ci)
            code = np.minimum(
                code, np.where(d <= hi + 1e-9, 0, np.where(d < hi + eps - 1e-9, 1, np.where(d <= hi + wi + 1e-9, 2, 3)))
            )
        return code

    vx, vy = band(gx, sx), band(gy, sy)
    on_road = (vx[None, :] == 0) | (vy[:, None] == 0)  # (ny, nx)
    X, Y = np.meshgrid(gx, gy)
    Z = terrain.height(X, Y) + np.where(on_road, 0.0, kerb_h)
    V = np.stack([X - origin[0], Y - origin[1], Z - origin[2]], axis=-1).reshape(-1, 3)
    nx, ny = gx.size, gy.size
    idx = np.arange(nx * ny).reshape(ny, nx)
    a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]
    F = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    cxs, cys = 0.5 * (gx[:-1] + gx[1:]), 0.5 * (gy[:-1] + gy[1:])
    bx, by = band(cxs, sx), band(cys, sy)
    BX, BY = bx[None, :], by[:, None]
    cell = np.where(
        (BX == 0) | (BY == 0),
        CLASS_ID["road"],
        np.where(
            (BX == 1) | (BY == 1),
            CLASS_ID["kerb"],
            np.where((BX == 2) | (BY == 2), CLASS_ID["sidewalk"], CLASS_ID["terrain"]),
        ),
    )
    cls = np.concatenate([cell.reshape(-1), cell.reshape(-1)]).astype(np.int16)
    return Mesh(V, F, cls, BASE_REFLECTANCE[cls], origin)


def _blocks_in(grid: StreetGrid, bbox: BBox) -> list[tuple[int, int]]:
    """Blocks ``(i, j)`` that overlap ``bbox``."""
    xmin, xmax, ymin, ymax = bbox
    bi = [i for i in range(grid.xs.size - 1) if grid.xs[i + 1] >= xmin and grid.xs[i] <= xmax]
    bj = [j for j in range(grid.ys.size - 1) if grid.ys[j + 1] >= ymin and grid.ys[j] <= ymax]
    return [(i, j) for i in bi for j in bj]


def scene_mesh(
    grid: StreetGrid,
    terrain: Terrain,
    bbox: BBox,
    seed_seq: np.random.SeedSequence,
    *,
    cache: dict[tuple[int, int], dict[str, np.ndarray]] | None = None,
    aligned_ground: bool = False,
) -> Mesh:
    """Ground plus every block object over ``bbox`` (world ``xmin, xmax, ymin, ymax``), one mesh.

    The mesh's origin is the centre of ``bbox`` on the ground, rounded to whole metres. A block's
    objects are the same whichever stretch builds it (its own seed, and ``cache``); the ground is
    too where ``aligned_ground`` (see :func:`ground_mesh`).

    Args:
        seed_seq: the sequence's root (see :func:`populate_blocks`).
        cache: block ``(i, j)`` -> its instance arrays, shared between stretches of one drive.
        aligned_ground: ``aligned`` of :func:`ground_mesh`.
    """
    cache = {} if cache is None else cache
    xmin, xmax, ymin, ymax = bbox
    origin = np.array([round(0.5 * (xmin + xmax)), round(0.5 * (ymin + ymax)), 0.0])
    origin[2] = round(float(terrain.height(origin[0], origin[1])))
    parts = [ground_mesh(grid, terrain, bbox, origin, aligned=aligned_ground)]
    for blk in _blocks_in(grid, bbox):
        if blk not in cache:
            cache[blk] = populate_blocks(grid, terrain, [blk], seed_seq).arrays()
        parts.append(instances_mesh(cache[blk], origin))
    offsets = np.cumsum([0] + [p.vertices.shape[0] for p in parts[:-1]])
    return Mesh(
        np.concatenate([p.vertices for p in parts]),
        np.concatenate([p.triangles + o for p, o in zip(parts, offsets)]),
        np.concatenate([p.cls for p in parts]),
        np.concatenate([p.refl for p in parts]),
        origin,
    )


def plan_chunks(positions: np.ndarray, extent: float = 200.0) -> list[tuple[int, int]]:
    """Split scans into stretches whose sensor positions ``(F, 3)`` fit in ``extent`` x ``extent`` m.

    Returns:
        ``[(start, stop), ...]`` half-open scan index ranges covering ``0..F``.
    """
    chunks, start = [], 0
    lo = hi = positions[0, :2].copy()
    for k in range(1, positions.shape[0]):
        nlo, nhi = np.minimum(lo, positions[k, :2]), np.maximum(hi, positions[k, :2])
        if np.any(nhi - nlo > extent):
            chunks.append((start, k))
            start, nlo, nhi = k, positions[k, :2].copy(), positions[k, :2].copy()
        lo, hi = nlo, nhi
    chunks.append((start, positions.shape[0]))
    return chunks
