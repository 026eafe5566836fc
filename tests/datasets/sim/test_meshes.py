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
