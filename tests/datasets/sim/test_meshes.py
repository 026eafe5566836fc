"""The simulated ground mesh: road, kerbs, sidewalks."""

from __future__ import annotations

import numpy as np

from hapose.datasets import sim


def test_ground_has_kerbs_and_sidewalks():
    grid = sim.make_street_grid(np.random.default_rng(3), 300.0)
    terrain = sim.make_terrain(np.random.default_rng(4))
    i0, j0 = grid.origin
    x, y = grid.xs[i0], grid.ys[j0]
    mesh = sim.ground_mesh(grid, terrain, (x - 60, x + 60, y - 60, y + 60), np.zeros(3))
    names = {sim.CLASS_NAMES[c] for c in np.unique(mesh.cls)}
    assert names == {"road", "kerb", "sidewalk", "terrain"}
    rel = mesh.vertices[:, 2] - terrain.height(mesh.vertices[:, 0], mesh.vertices[:, 1])
    assert set(np.round(np.unique(rel), 6)) == {0.0, 0.15}  # road level and 15 cm kerbs


def _triangles_inside(mesh, box) -> np.ndarray:
    """World corners ``(T, 9)`` of the mesh's triangles that lie inside ``box``, in a canonical order."""
    xmin, xmax, ymin, ymax = box
    tri = (mesh.vertices + mesh.origin)[mesh.triangles]  # (T, 3, 3)
    inside = ((tri[..., 0] >= xmin) & (tri[..., 0] <= xmax) & (tri[..., 1] >= ymin) & (tri[..., 1] <= ymax)).all(1)
    flat = np.round(tri[inside].reshape(-1, 9), 6)
    return flat[np.lexsort(flat.T[::-1])]


def test_aligned_ground_is_the_same_whichever_stretch_builds_it():
    """A drive with revisits builds one place from two stretches: with ``aligned`` the two meshes
    share every triangle there (the lines sit on a world lattice); without, they do not."""
    grid = sim.make_street_grid(np.random.default_rng(3), 300.0)
    terrain = sim.make_terrain(np.random.default_rng(4))
    i0, j0 = grid.origin
    x, y = grid.xs[i0], grid.ys[j0]
    a, b = (x - 61.3, x + 40.0, y - 50.0, y + 50.0), (x - 20.0, x + 77.7, y - 42.9, y + 60.0)
    overlap = (x - 15.0, x + 35.0, y - 38.0, y + 45.0)
    for aligned, same in ((True, True), (False, False)):
        ma = sim.ground_mesh(grid, terrain, a, np.array([x - 10, y, 0.0]), aligned=aligned)
        mb = sim.ground_mesh(grid, terrain, b, np.array([x + 30, y + 9, 1.0]), aligned=aligned)
        ta, tb = _triangles_inside(ma, overlap), _triangles_inside(mb, overlap)
        assert ta.shape[0] > 100
        assert (ta.shape == tb.shape and np.allclose(ta, tb, rtol=0, atol=1e-6)) is same
