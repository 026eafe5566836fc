"""What the simulator puts along the streets."""

from __future__ import annotations

import numpy as np

from hapose.datasets import sim


def test_blocks_hold_every_kind_of_street_object():
    ss = sim.sequence_seed(0, "00")
    grid = sim.make_street_grid(np.random.default_rng(1), 400.0)
    terrain = sim.make_terrain(np.random.default_rng(2))
    i0, j0 = grid.origin
    inst = sim.populate_blocks(grid, terrain, [(i0 + di, j0 + dj) for di in (-1, 0) for dj in (-1, 0)], ss).arrays()
    found = {sim.CLASS_NAMES[c] for c in np.unique(inst["cls"])}
    assert {"building", "glass", "car", "pole", "trunk", "vegetation"} <= found
    assert found & {"wall", "fence"}
    mesh = sim.instances_mesh(inst, np.zeros(3))
    assert mesh.triangles.shape[0] == mesh.cls.shape[0] == mesh.refl.shape[0]
    assert mesh.triangles.max() < mesh.vertices.shape[0]


def test_span_keeps_the_bounds_it_is_given():
    from hapose.datasets.sim.scene import Span

    s = Span.around(2.5, 0.25)
    assert (s.lo, s.hi) == (2.5 - 0.25, 2.5 + 0.25)
    assert s.mid == 0.5 * (s.lo + s.hi) and s.length == s.hi - s.lo


def test_a_block_is_the_same_whichever_stretch_builds_it():
    """A street driven twice sees the same objects: a block's come from its own seed, not from the
    blocks built with it or before it."""
    ss = sim.sequence_seed(0, "00")
    grid = sim.make_street_grid(np.random.default_rng(1), 400.0)
    terrain = sim.make_terrain(np.random.default_rng(2))
    i0, j0 = grid.origin
    alone = sim.populate_blocks(grid, terrain, [(i0, j0)], ss).arrays()
    n = len(alone["kind"])
    assert n > 50
    for others in ([(i0 - 1, j0), (i0, j0)], [(i0, j0), (i0 + 1, j0 - 1)]):
        together = sim.populate_blocks(grid, terrain, others, ss).arrays()
        at = others.index((i0, j0))
        start = 0 if at == 0 else len(sim.populate_blocks(grid, terrain, others[:at], ss).kind)
        for key, value in alone.items():
            np.testing.assert_array_equal(together[key][start : start + n], value)
